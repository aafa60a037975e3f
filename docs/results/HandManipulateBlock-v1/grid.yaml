env_id: HandManipulateBlock-v1
modes:
- uniform
- pher
- pher_weighted
seeds:
- 0
epochs: 3
extra_args:
- --torch-threads
- '1'
