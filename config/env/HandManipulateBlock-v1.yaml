# HandManipulateBlock-v1, the Figure 6 grid: uniform, pher, pher_weighted, seeds 0-1, 1M env steps.
# The same file for every mode (compare.py passes it as `--params-file`; run_stack applies it for --env).
#
# Why these values: episodes are 100 steps (Fetch: 50), so the default cycle (4 episodes, 20 updates)
# would replay only ~50 samples per env step; published HER runs on the Hand tasks (baselines, ~40M env
# steps, success ~0.2-0.67) use Fetch's update rule per episode, i.e. the same samples per episode step
# as Fetch. Hence:
# - train.updates_per_cycle 40: 40 updates x 1024 / 400 env steps = ~100 samples per env step, as on Fetch.
# - replay.beta_annealing_updates 100000: beta reaches 1 at the end of the 1M budget
#   (100 epochs x 25 cycles x 40 updates).
# - train.epochs 100: 100 x 10000 env steps = 1M.
# Everything else as FetchPush (3x256, batch 1024, gamma 0.98); at 1M env steps (2.5% of the published
# budgets) expect small success values.
/**:
  ros__parameters:
    train:
      epochs: 100
      updates_per_cycle: 40
    replay:
      beta_annealing_updates: 100000
