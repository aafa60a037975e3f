"""The learner side: what turns step records into stored episodes and gradient updates.

- :mod:`.core` — the ROS-free learning core that the in-process trainer and the learner node share;
- :mod:`.loop` — the learner node's ROS-free training loop (its training thread, epochs, evaluation, stats);
- :mod:`.node` — the learner node (``pher-learner-node``);
- :mod:`.episode_assembly` — step records → whole episodes (drops counted by reason);
- :mod:`.bag_ingest` — the same assembly over a recorded bag (``--from-bag``);
- :mod:`.bag_cli` — the installed ``pher-bag`` (its ``episodes`` verb assembles as training does).
"""
