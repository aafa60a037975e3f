replay:
  mode: pher
  capacity_transitions: 1000000
  replay_k: 4
  alpha: 0.6
  beta0: 0.0
  beta_annealing_updates: 50000
  priority_epsilon: 1.0e-06
  relabel: future
  future_fraction: 0.4
  actual_fraction: 0.4
network:
  hidden_size: 256
  hidden_layers: 3
  layer_norm: false
ddpg:
  gamma: 0.98
  polyak: 0.95
  actor_lr: 0.001
  critic_lr: 0.001
  action_l2: 1.0
  observation_clip: 5.0
  normalizer_eps: 0.01
  batch_size: 1024
  target_update_interval: 20
  clip_target: true
  target_clip: auto
  matmul_precision: fp32
  update_path: fused
exploration:
  random_eps: 0.3
  noise_eps: 0.2
train:
  env_id: FetchPickAndPlace-v4
  env_module: ''
  seed: 0
  epochs: 120
  cycles_per_epoch: 25
  episodes_per_cycle: 4
  num_envs: 4
  updates_per_cycle: 40
  test_episodes: 10
  torch_threads: 1
  warmup_episodes: 0
  overlap_updates: false
  env_processes: 1
