env_id: FetchPush-v4
modes:
- pher
seeds:
- 0
- 1
- 2
epochs: 60
extra_args:
- --torch-threads
- '1'
- --ddpg.matmul_precision
- bf16
- --ddpg.update_path
- fused
