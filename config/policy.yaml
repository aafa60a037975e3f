# The policy node's own parameters (the network and exploration come from stack.yaml's /** entry).
pher_policy:
  ros__parameters:
    # Hold new training episodes while this many finished episodes wait for the learner (0: never):
    # keeps rollouts from running far ahead of the updates on a busy machine.
    max_backlog_episodes: 8
    stats_period_s: 1.0
    # Start a training episode only on a sim whose steps the learner subscribes to (nothing acted and lost
    # before it listens or while it is respawned); false acts without a learner.
    wait_for_learner: true
