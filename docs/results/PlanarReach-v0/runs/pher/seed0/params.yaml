/**:
  ros__parameters:
    replay.mode: pher
    replay.capacity_transitions: 1000000
    replay.replay_k: 4
    replay.alpha: 0.6
    replay.beta0: 0.4
    replay.beta_annealing_updates: 25000
    replay.priority_epsilon: 1.0e-06
    replay.relabel: future
    replay.future_fraction: 0.4
    replay.actual_fraction: 0.4
    network.hidden_size: 64
    network.hidden_layers: 3
    network.layer_norm: false
    ddpg.gamma: 0.98
    ddpg.polyak: 0.95
    ddpg.actor_lr: 0.001
    ddpg.critic_lr: 0.001
    ddpg.action_l2: 1.0
    ddpg.observation_clip: 5.0
    ddpg.normalizer_eps: 0.01
    ddpg.batch_size: 256
    ddpg.target_update_interval: 20
    ddpg.clip_target: true
    ddpg.target_clip: auto
    ddpg.matmul_precision: fp32
    ddpg.update_path: fused
    exploration.random_eps: 0.3
    exploration.noise_eps: 0.2
    train.env_id: PlanarReach-v0
    train.env_module: examples.planar_reach
    train.seed: 0
    train.epochs: 5
    train.cycles_per_epoch: 10
    train.episodes_per_cycle: 4
    train.num_envs: 2
    train.updates_per_cycle: 40
    train.test_episodes: 10
    train.torch_threads: 1
    train.warmup_episodes: 0
    train.overlap_updates: false
    train.env_processes: 1
pher_learner:
  ros__parameters:
    weights_interval: 0
    checkpoint_period_s: 120.0
    eval_round_timeout_s: 10.0
    stats_period_s: 0.5
pher_policy:
  ros__parameters:
    max_backlog_episodes: 8
    stats_period_s: 1.0
    wait_for_learner: true
