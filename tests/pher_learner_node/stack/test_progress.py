"""run_stack's progress bar postfix (ROS-free, the bar disabled): what it shows, and only when there is something."""

from __future__ import annotations

from pher_learner_node.stack.progress import Progress
from pher_msgs_py import LearnerStats


def test_the_postfix_shows_drops_env_failures_and_respawns_only_when_there_are_some() -> None:
    progress = Progress(epochs=5, description="test", enabled=False)
    assert progress.postfix() == "waiting for the learner"
    progress.update(LearnerStats(epoch=1, env_steps=5000, updates=100, test_success=0.5), now=0.0)
    progress.update(LearnerStats(epoch=1, env_steps=6000, updates=120, test_success=0.5), now=2.0)
    quiet = progress.postfix()
    assert quiet.startswith("steps 6000, updates 120, success 0.50, 500 steps/s, buffer ")
    assert "dropped" not in quiet and "env failures" not in quiet and "respawns" not in quiet
    progress.env_failures, progress.respawns = 2, 1
    progress.update(LearnerStats(epoch=2, env_steps=7000, updates=140, dropped_incomplete=3), now=4.0)
    assert progress.postfix().endswith("dropped 3, env failures 2, respawns 1")
    progress.close()
