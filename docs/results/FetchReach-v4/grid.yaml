env_id: FetchReach-v4
modes:
- uniform
- per
- pher
- pher_weighted
- none
seeds:
- 0
- 1
- 2
- 3
- 4
epochs: 10
extra_args:
- --cycles
- '10'
- --episodes-per-cycle
- '2'
- --num-envs
- '2'
- --updates-per-cycle
- '10'
- --batch-size
- '256'
- --network.hidden_size
- '64'
- --test-episodes
- '10'
- --torch-threads
- '1'
- --replay.beta_annealing_updates
- '1000'
