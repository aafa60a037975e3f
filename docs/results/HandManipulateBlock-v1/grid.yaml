env_id: HandManipulateBlock-v1
modes:
- uniform
- pher
- pher_weighted
seeds:
- 0
- 1
epochs: 100
extra_args:
- --params-file
- config/env/HandManipulateBlock-v1.yaml
- --replay.beta0
- '0.0'
- --torch-threads
- '1'
- --ddpg.update_path
- fused
- --train.overlap_updates
- 'false'
- --ddpg.matmul_precision
- fp32
