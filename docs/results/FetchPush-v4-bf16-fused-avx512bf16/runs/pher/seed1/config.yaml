replay:
  mode: pher
  capacity_transitions: 1000000
  replay_k: 4
  alpha: 0.6
  beta0: 0.4
  beta_annealing_updates: 25000
  priority_epsilon: 1.0e-06
network:
  hidden_size: 256
  hidden_layers: 3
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
  matmul_precision: bf16
  update_path: fused
exploration:
  random_eps: 0.3
  noise_eps: 0.2
train:
  env_id: FetchPush-v4
  seed: 1
  epochs: 60
  cycles_per_epoch: 25
  episodes_per_cycle: 4
  num_envs: 4
  updates_per_cycle: 20
  test_episodes: 10
  torch_threads: 1
  warmup_episodes: 0
  overlap_updates: false
  env_processes: 1
