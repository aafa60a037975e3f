# FetchPickAndPlace-v4, the Figure 6 grid: uniform, pher, pher_weighted, seeds 0-2, 500k env steps.
# The same file for every mode (compare.py passes it as `--params-file`; run_stack applies it for --env).
#
# Why these values: everything not set here is the FetchPush config (3x256, batch 1024, 4 envs,
# 20 updates per 200 env steps = ~100 replayed samples per env step, gamma 0.98), which
# config_search.py found best on Push (docs/results/README.md) and with which Push solves at
# 145k-240k env steps. PickAndPlace has Push's observation, goal and action spaces. The published
# anchor (spitis/mrl's DDPG+HER benchmark, one process, 8 envs, 3x512 with LayerNorm, batch 2000:
# ~0.8 at 500k and ~0.9 at ~550k env steps) replays far more: its train loop counts every env's step
# and calls one update of batch 2000 every 2 env steps, after 5k warm-up transitions, so 1,000 samples
# per env step, 10x ours, on networks with ~4x the FLOPs per sample (~40x the update compute per env
# step). At 25 ms per batch-1024 update (3x256, fp32, 2 threads, AVX2-only EPYC) that ratio alone is
# ~25 ms per env step, ~4 h of updates per 600k-step run on both cores. The levers are measured one at
# a time in docs/results/FetchPickAndPlace-v4-search.
# - replay.beta_annealing_updates: beta reaches 1 at the end of the 500k-step budget
#   (100 epochs x 500 updates = 50k updates) instead of at 250k (the 50-epoch default).
# - train.epochs: the budget, 100 epochs x 5000 env steps = 500k.
/**:
  ros__parameters:
    train:
      epochs: 100
    replay:
      beta_annealing_updates: 50000
