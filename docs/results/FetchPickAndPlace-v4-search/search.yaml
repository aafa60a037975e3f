env_id: FetchPickAndPlace-v4
mode: pher
target: 0.9
max_epochs: 120
seeds:
- 0
common_args:
- --params-file
- config/env/FetchPickAndPlace-v4.yaml
- --replay.beta0
- '0.0'
- --torch-threads
- '1'
candidates:
  action_l2_0.01:
  - --ddpg.action_l2
  - '0.01'
  explore_0.2_0.1:
  - --exploration.random_eps
  - '0.2'
  - --exploration.noise_eps
  - '0.1'
  future_actual_0.4_0.4:
  - --replay.relabel
  - future_actual
  - --replay.future_fraction
  - '0.4'
  - --replay.actual_fraction
  - '0.4'
  layer_norm:
  - --network.layer_norm
  - 'true'
  updates_40:
  - --train.updates_per_cycle
  - '40'
  target_every_10:
  - --ddpg.target_update_interval
  - '10'
