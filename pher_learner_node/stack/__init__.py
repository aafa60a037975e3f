"""run_stack: the whole ROS 2 stack as supervised processes (supervisor, settings, progress, CLI)."""
