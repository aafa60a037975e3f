"""Config ↔ flat ROS parameters ↔ CLI, and config/learner.yaml mirroring the dataclasses."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest
import yaml

from pher_learner_node.config import ConfigError, LearnerConfig, ReplayConfig, ReplayMode
from pher_learner_node.params import ParameterError, add_arguments, field_docs, flatten, overrides_from_args, unflatten

ROOT = Path(__file__).resolve().parents[2]


def test_flatten_names_and_enum_values() -> None:
    flat = flatten(LearnerConfig())
    assert flat["replay.alpha"] == 0.6 and flat["replay.mode"] == "pher"
    assert flat["ddpg.clip_target"] is True and flat["train.env_id"] == "FetchPush-v4"
    assert all(isinstance(v, bool | int | float | str) for v in flat.values())


@pytest.mark.parametrize("mode", list(ReplayMode))
def test_round_trip_every_mode(mode: ReplayMode) -> None:
    config = LearnerConfig(replay=ReplayConfig(mode=mode, alpha=0.7, capacity_transitions=5000))
    assert unflatten(LearnerConfig, flatten(config)) == config


def test_unflatten_errors() -> None:
    with pytest.raises(ParameterError, match=r"unknown parameter\(s\) \['replay.alfa'\]"):
        unflatten(LearnerConfig, {"replay.alfa": 0.5})
    with pytest.raises(ParameterError, match=re.escape("ddpg.batch_size: expected int, got float")):
        unflatten(LearnerConfig, {"ddpg.batch_size": 256.0})
    with pytest.raises(ParameterError, match=re.escape("replay.mode: 'greedy' is not one of")):
        unflatten(LearnerConfig, {"replay.mode": "greedy"})
    with pytest.raises(ParameterError, match=re.escape("ddpg.clip_target: expected bool")):
        unflatten(LearnerConfig, {"ddpg.clip_target": 1})
    with pytest.raises(ConfigError, match=re.escape("replay.alpha")):
        unflatten(LearnerConfig, {"replay.alpha": -1.0})


def test_int_is_accepted_for_float_fields() -> None:
    assert unflatten(LearnerConfig, {"ddpg.action_l2": 2}).ddpg.action_l2 == 2.0


def test_cli_full_names_and_aliases() -> None:
    parser = argparse.ArgumentParser(allow_abbrev=False)
    add_arguments(parser, LearnerConfig, {"--replay": "replay.mode", "--env": "train.env_id"})
    args = parser.parse_args(["--replay", "uniform", "--replay.alpha", "0.5", "--env", "FetchReach-v4",
                              "--ddpg.clip_target", "false", "--train.num_envs", "2",
                              "--train.episodes_per_cycle", "2"])  # fmt: skip
    overrides = overrides_from_args(args, LearnerConfig)
    assert overrides == {
        "replay.mode": "uniform", "replay.alpha": 0.5, "train.env_id": "FetchReach-v4",
        "ddpg.clip_target": False, "train.num_envs": 2, "train.episodes_per_cycle": 2,
    }  # fmt: skip
    config = unflatten(LearnerConfig, overrides)
    assert config.replay.mode is ReplayMode.UNIFORM and config.replay.alpha == 0.5
    with pytest.raises(SystemExit):
        parser.parse_args(["--replay", "bogus"])


def test_every_field_has_a_docstring() -> None:
    docs = field_docs(LearnerConfig)
    assert set(docs) == set(flatten(LearnerConfig()))
    assert all(docs.values()), [name for name, doc in docs.items() if not doc]


def test_learner_yaml_mirrors_the_dataclasses() -> None:
    document = yaml.safe_load((ROOT / "config" / "learner.yaml").read_text())
    params = document["/**"]["ros__parameters"]
    flat = {f"{section}.{name}": value for section, fields in params.items() for name, value in fields.items()}
    expected = flatten(LearnerConfig())
    # the one default that depends on the CPU is left out of the file, and said so in a comment
    del expected["ddpg.matmul_precision"]
    assert flat == expected
    assert "# matmul_precision is not set here" in (ROOT / "config" / "learner.yaml").read_text()


def test_the_network_and_relabel_options_are_flags_and_old_records_read_as_before() -> None:
    """``network.layer_norm``, ``replay.relabel`` and its fractions are flags like every field, and a
    record written before the fields existed (a checkpoint's or run folder's flat config) reads as
    the values those runs had, which are the defaults: no LayerNorm, HER future relabelling."""
    from pher_learner_node.config import RelabelStrategy
    from pher_learner_node.params import unflatten_recorded

    parser = argparse.ArgumentParser(allow_abbrev=False)
    add_arguments(parser, LearnerConfig)
    args = ["--network.layer_norm", "true", "--replay.relabel", "future_actual", "--replay.future_fraction", "0.5",
            "--replay.actual_fraction", "0.3"]  # fmt: skip
    overrides = overrides_from_args(parser.parse_args(args), LearnerConfig)
    assert overrides == {"network.layer_norm": True, "replay.relabel": "future_actual", "replay.future_fraction": 0.5,
                         "replay.actual_fraction": 0.3}  # fmt: skip
    config = unflatten(LearnerConfig, overrides)
    assert config.network.layer_norm is True and config.replay.relabel is RelabelStrategy.FUTURE_ACTUAL
    assert (config.replay.future_fraction, config.replay.actual_fraction) == (0.5, 0.3)
    with pytest.raises(SystemExit):
        parser.parse_args(["--replay.relabel", "final"])
    recorded = flatten(LearnerConfig())
    for name in ("network.layer_norm", "replay.relabel", "replay.future_fraction", "replay.actual_fraction"):
        del recorded[name]
    old = unflatten_recorded(LearnerConfig, recorded)
    assert old.network.layer_norm is False and old.replay.relabel is RelabelStrategy.FUTURE
