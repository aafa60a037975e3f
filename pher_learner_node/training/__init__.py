"""In-process training: the trainer and the rollouts it steps.

- :mod:`.train_local` — ``pher-train-local``: collect, update and evaluate in one process (each epoch's CSV row,
  checkpoints, resume);
- :mod:`.rollout` — N goal envs (made by :func:`pher_sim_node.envs.make_env`) stepped in lockstep with batched actions (``task_info``);
- :mod:`.env_workers` — a share of those envs in worker processes (``train.env_processes``);
- :mod:`.rollout_worker` — the training rollouts in a child process (``train.overlap_updates``);
- :mod:`.child_process` — the spawned child that answers one request at a time, which both use.
"""
