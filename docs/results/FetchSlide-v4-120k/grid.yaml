env_id: FetchSlide-v4
modes:
- uniform
- pher
- pher_weighted
seeds:
- 0
- 1
epochs: 24
extra_args:
- --torch-threads
- '1'
