env_id: FetchPickAndPlace-v4
modes:
- uniform
- pher
- pher_weighted
seeds:
- 0
- 1
- 2
epochs: 100
extra_args:
- --params-file
- config/env/FetchPickAndPlace-v4.yaml
- --replay.beta0
- '0.0'
- --torch-threads
- '1'
