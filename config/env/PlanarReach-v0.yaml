# The example task of examples/planar_reach.py:
#   python scripts/run_stack.py --env-module examples.planar_reach --env PlanarReach-v0
# One epoch = 10 cycles x 4 episodes = 2000 env steps; 10 updates per episode at batch 256 (twice FetchReach's
# quick demo: the arm's goals spread over its whole reach), 3x64 networks.
/**:
  ros__parameters:
    train:
      epochs: 5
      cycles_per_epoch: 10
      episodes_per_cycle: 4
      num_envs: 2
      updates_per_cycle: 40
      test_episodes: 10
    ddpg:
      batch_size: 256
    network:
      hidden_size: 64
