env_id: FetchPush-v4
modes:
- uniform
- pher
- pher_weighted
seeds:
- 0
- 1
epochs: 42
extra_args:
- --torch-threads
- '1'
