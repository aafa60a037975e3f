env_id: FetchPush-v4
modes:
- uniform
- pher
- pher_weighted
seeds:
- 0
- 1
- 2
epochs: 60
extra_args:
- --torch-threads
- '1'
