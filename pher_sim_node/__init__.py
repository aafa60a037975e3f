"""pher_sim_node: a MuJoCo goal env (Fetch, ShadowHand) on ROS 2 topics, in lockstep with the policy.

- :mod:`pher_sim_node.envs`: the one env factory (any registered gymnasium goal env, ``MODULE:ID``) and its checks.
- :mod:`pher_sim_node.env_catalog`: action names, joints and reward bounds of each env (the paper's, any other).
- :mod:`pher_sim_node.config`: :class:`~pher_sim_node.config.SimConfig`, the parameters of one env.
- :mod:`pher_sim_node.core`: the ROS-free lockstep state machine (:class:`~pher_sim_node.core.SimCore`).
- :mod:`pher_sim_node.outcomes`: what one input did (rejections, outcomes, counters, env failures).
- :mod:`pher_sim_node.node`: the thin rclpy node (``python -m pher_sim_node``).
- :mod:`pher_sim_node.batch_node`: several envs in one process; :mod:`pher_sim_node.shell`: what both nodes share.
- :mod:`pher_sim_node.gym_client`: :class:`~pher_sim_node.gym_client.RosGoalEnv`, a gymnasium env over ROS.
"""
