# run_stack's defaults (ROS 2 params-file syntax; see pher_learner_node/stack/settings.py).
# Precedence: dataclass defaults < this file + policy.yaml < config/env/<env_id>.yaml < the CLI.

# Shared by the learner and the policy node: the LearnerConfig (pher_learner_node/config.py).
# Anything not listed keeps the dataclass default (see that file for the reasoning behind them).
/**:
  ros__parameters:
    train:
      env_id: FetchPush-v4
      seed: 0
      epochs: 50
      # One epoch = cycles_per_epoch x episodes_per_cycle training episodes (the in-process trainer's
      # definition); updates_per_cycle / episodes_per_cycle = updates per collected episode.
      cycles_per_epoch: 25
      episodes_per_cycle: 4
      num_envs: 2
      updates_per_cycle: 20
      test_episodes: 10
      # torch threads of the learner's update thread; the other core runs sims + policy.
      torch_threads: 1
    replay:
      mode: pher

# The learner node's own parameters.
pher_learner:
  ros__parameters:
    weights_interval: 0          # 0: publish weights every train.updates_per_cycle updates
    checkpoint_period_s: 120.0
    eval_round_timeout_s: 10.0
    stats_period_s: 0.5

# The launcher: how many sims, respawn limit, and parameters passed to every sim node (sim.*).
run_stack:
  ros__parameters:
    num_sims: 2
    # training sims per sim process (one step batch and one command batch per round for all of them,
    # docs/topics.md); 1: a process per sim on its own topics
    envs_per_process: 1
    eval_sims: 1
    max_respawns: 3
    sim:
      # joint_states and clock (tools' topics) at most 20 times a wall second, not after each of a
      # training sim's ~400 steps a second (docs/sim_node.md); 0: after every step, the sim's own default
      tools_rate_hz: 20.0
