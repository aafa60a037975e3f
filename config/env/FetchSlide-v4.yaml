# FetchSlide-v4, the Figure 6 grid (uniform, pher, pher_weighted, seeds 0-2, 1M env steps) and
# its hindsight-weighting ablation (pher_weighted_* at 500k, the best at 1M). The same file for every
# mode (compare.py passes it as `--params-file`; run_stack applies it for --env).
#
# Anchors: DDPG+HER in one process with 8 envs reaches ~0.6 at 1M and ~0.8 at 2.5M env steps.
# The one DDPG+HER Slide config we could read, mrl's `best_slide_config` (which its Fetch benchmark
# script uses), has 3x512, batch 2000, gamma 0.98, one update per 16 env steps, action L2 0.01 and
# 10k random-action env steps before learning. From it:
# - ddpg.action_l2 0.01 (ours 1.0, baselines' default): Slide is won by one hard push that sends the
#   puck to a goal beyond the arm's reach; a penalty of 1.0 on mean(a^2) pulls the actor towards
#   small actions. mrl lowers it to 0.01 for this task's config.
# - train.warmup_episodes 200 (= 10k env steps of uniform random actions before the first cycle):
#   mrl's initial exploration; Slide's successes are rarer than Push's, and without it the first
#   epochs' replay holds only the untrained actor's small pushes. Counted in the env-step budget.
# - replay.beta_annealing_updates 49000: beta reaches 1 at the ablation's 500k env steps
#   (98 epochs x 500 updates, after the 10k warm-up steps), so every ablation run sees the whole
#   schedule and the 1M runs continue the same runs (compare.py resumes them) at beta = 1.
# - train.epochs 198: 10k warm-up + 198 x 5000 = 1M env steps.
# Kept from FetchPush: 3x256 and batch 1024 (3x512 at batch 2000 costs ~4x per update, ~0.15 s on a 2-core AMX Xeon:
# a 1M-step run would take ~4 h of updates alone), ~100 samples per env step (mrl: 1,000, one batch-2000 update every 2 env steps), and
# gamma 0.98: mrl's Slide config uses 0.98 too; we found no published DDPG+HER Slide run with a gamma
# closer to 1, so changing it would be an untested guess.
/**:
  ros__parameters:
    train:
      epochs: 198
      warmup_episodes: 200
    ddpg:
      action_l2: 0.01
    replay:
      beta_annealing_updates: 49000
