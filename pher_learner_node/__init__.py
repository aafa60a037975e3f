"""PHER learner: ROS-free learning core (replay, HER, DDPG) and the thin learner/policy ROS nodes."""
