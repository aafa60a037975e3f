# The quick demo: python scripts/run_stack.py --env FetchReach-v4 --epochs 5  (test success >= 0.9).
# One epoch = 10 cycles x 4 episodes = 2000 env steps, 5 updates per episode at batch 256, 3x64 networks.
# In-process (train_local, same config): 1.0 test success at epoch 3-5, ~32 s for 5 epochs.
/**:
  ros__parameters:
    train:
      epochs: 5
      cycles_per_epoch: 10
      episodes_per_cycle: 4
      num_envs: 2
      updates_per_cycle: 20
      test_episodes: 10
    ddpg:
      batch_size: 256
    network:
      hidden_size: 64
