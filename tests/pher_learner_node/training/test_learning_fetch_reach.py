"""CI learning tests: FetchReach-v4 reaches test success >= 0.9 in-process within 3 epochs, per replay mode and option.

Real MuJoCo, real DDPG, the quick-demo config (:func:`tests.pher_learner_node.conftest.reach_config`: 3 epochs of
2000 env steps, 3x64, 1 torch thread). The budget is in env steps, not seconds: the run is seeded, so it learns or
fails the same way on a slow CPU (a wall-clock budget would fail runs that learned on a CI runner 3x slower
than a developer's). The PHER run with the defaults is the pytest-session fixture ``reach_run``, whose
checkpoint the evaluation test also uses (one training for both).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from pher_learner_node.config import ReplayMode
from tests.pher_learner_node.conftest import ReachRun, learn_reach, reach_config


def _assert_learned(label: str, run: ReachRun) -> None:
    print(f"{label}: test success per epoch {run.curve}, {run.seconds:.1f} s")
    assert run.epochs == [1, 2, 3] and run.env_steps == 6000, (run.epochs, run.env_steps)
    assert run.curve[-1] >= 0.9, f"{label} did not learn FetchReach: {run.curve}"


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_fetch_reach_learns_with_pher(reach_run: ReachRun) -> None:
    _assert_learned("pher", reach_run)


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_fetch_reach_learns_with_uniform_replay(tmp_path: Path) -> None:
    _assert_learned("uniform", learn_reach(reach_config(ReplayMode.UNIFORM), tmp_path))


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize(
    ("mode", "options"),
    [
        (ReplayMode.PHER, {"network.layer_norm": True}),
        (
            ReplayMode.PHER,
            {"replay.relabel": "future_actual", "replay.future_fraction": 0.4, "replay.actual_fraction": 0.4},
        ),
    ],
    ids=["pher-layer_norm", "pher-future_actual"],
)
def test_fetch_reach_learns_with_the_network_and_relabel_options(
    mode: ReplayMode, options: dict[str, object], tmp_path: Path
) -> None:
    """The options learn the same task to the same threshold in the same env steps as the defaults:
    ``network.layer_norm`` (the default fused update, with its hand-written norm backward) and
    ``replay.relabel future_actual`` at mrl's 0.4 / 0.4."""
    _assert_learned(f"{mode.value} {options}", learn_reach(reach_config(mode, options), tmp_path))
