# FetchPickAndPlace-v4, the Figure 6 grid: uniform, pher, pher_weighted, seeds 0-2, 500k env steps.
# The same file for every mode (compare.py passes it as `--params-file`; run_stack applies it for --env).
#
# Why these values: everything not set here is the FetchPush config (3x256, batch 1024, 4 envs,
# 20 updates per 200 env steps = ~100 replayed samples per env step, gamma 0.98), which
# config_search.py found best on Push (docs/results/README.md) and with which Push solves at
# 145k-240k env steps. PickAndPlace has Push's observation, goal and action spaces; the published
# anchor (DDPG+HER, one process, 8 envs, 3x512, batch 2000: ~0.9 at ~550k env steps) uses about the
# same ~125 samples per env step, so no other change has evidence behind it on this budget.
# - replay.beta_annealing_updates: beta reaches 1 at the end of the 500k-step budget
#   (100 epochs x 500 updates = 50k updates) instead of at 250k (the 50-epoch default).
# - train.epochs: the budget, 100 epochs x 5000 env steps = 500k.
/**:
  ros__parameters:
    train:
      epochs: 100
    replay:
      beta_annealing_updates: 50000
