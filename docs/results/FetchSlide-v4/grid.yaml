env_id: FetchSlide-v4
modes:
- uniform
- pher
- pher_weighted
- pher_weighted_per_tree
seeds:
- 0
- 1
- 2
epochs: 198
extra_args:
- --params-file
- config/env/FetchSlide-v4.yaml
- --replay.beta0
- '0.0'
- --torch-threads
- '1'
- --ddpg.update_path
- fused
- --train.overlap_updates
- 'false'
