"""Deterministic sample records (the same in every process), for the DDS round-trip test."""

from __future__ import annotations

import numpy as np

from pher_msgs_py import EnvSpec, JointCommand, LearnerStats, PolicyStats, StepRecord, WeightsPayload


def samples(seed: int = 7) -> dict[str, object]:
    rng = np.random.default_rng(seed)
    return {
        "step": StepRecord(
            12,
            49,
            rng.normal(size=25) * 1e3,
            rng.normal(size=3),
            rng.normal(size=3),
            rng.uniform(-1, 1, 4),
            -1.0,
            False,
            True,
            False,
        ),
        "command": JointCommand(2**40, 7, rng.uniform(-1, 1, 20)),
        "spec": EnvSpec(
            "hand_0",
            "HandManipulateBlock-v1",
            3,
            61,
            7,
            20,
            tuple(f"a{i}" for i in range(20)),
            (-1.0,) * 20,
            (1.0,) * 20,
            100,
            0.04,
            joint_names=("robot0:WRJ1", "robot0:WRJ0"),
        ),
        "weights": WeightsPayload(
            5,
            {"actor.0.weight": rng.normal(size=(8, 4)).astype(np.float32), "normalizer.mean": rng.normal(size=4)},
            {"hidden_size": 8},
        ),
        "learner_stats": LearnerStats(updates=1234, env_steps=2**50, test_success=0.875, mean_q=-3.25),
        "policy_stats": PolicyStats(commands_sent=99, latency_mean_ms=0.41),
    }
