"""The thin rclpy shell around :class:`~pher_sim_node.core.SimCore` (see docs/sim_node.md).

Threads: the *lockstep thread* owns the core (every env call happens there) and waits directly on the
command subscription (:mod:`pher_sim_node.direct`) with a timeout, so an idle sim sleeps in the kernel.
An *executor thread* serves the reset service, parameter services, the step publisher's matched events and
the diagnostics timer; it hands work to the lockstep thread through a queue and a guard condition.
The main thread only waits for SIGINT/SIGTERM (see ``__main__``).
"""

from __future__ import annotations

import functools
import os
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.context import Context
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from pher_msgs_py import StepRecord, qos_profiles, topics
from pher_msgs_py.fast_codec import RawCommandCodec, RawStepCodec
from pher_msgs_py.parameters import sim_id_list
from pher_sim_node.batch_node import SimBatchNode
from pher_sim_node.config import Mode, SimConfig, TimeoutPolicy
from pher_sim_node.core import SimCore
from pher_sim_node.direct import DirectReader
from pher_sim_node.env_topics import EnvTopics
from pher_sim_node.outcomes import PROGRESS, EnvResetError, Outcome, OutcomeKind
from pher_sim_node.requests import RequestQueue
from pher_sim_node.shell import IDLE_WAIT_S, NO_JOINT_STATES, NODE_NAME, SimShell

FLOAT = ParameterDescriptor(dynamic_typing=True)


def read_parameters(node: Node) -> tuple[SimConfig, dict[str, Any]]:
    """Declare and validate the sim node's parameters (both sim nodes): the env's SimConfig and the rest."""
    declared: dict[str, Any] = {
        "env_id": "FetchPush-v4",
        "env_module": "",
        "sim_id": "",
        "seed": 0,
        "mode": Mode.LOCKSTEP.value,
        "timeout_policy": TimeoutPolicy.REPUBLISH.value,
        "max_timeout_republish": 10,
        "max_episode_steps": 0,
        "first_episode": 0,
        "camera_enabled": False,
        "camera_width": 320,
        "camera_height": 240,
    }
    floats = {"step_timeout_s": 1.0, "rate_hz": 25.0, "camera_rate_hz": 10.0, "diagnostics_period_s": 1.0,
              "tools_rate_hz": 0.0}  # fmt: skip
    values = {name: node.declare_parameter(name, default).value for name, default in declared.items()}
    for name, default in floats.items():
        value = node.declare_parameter(name, default, FLOAT).value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"parameter {name} must be a number, got {value!r}")
        values[name] = float(value)
    for name, enum in (("mode", Mode), ("timeout_policy", TimeoutPolicy)):
        choices = [member.value for member in enum]
        if values[name] not in choices:
            raise ValueError(f"parameter {name} must be one of {choices}, got {values[name]!r}")
    if values["camera_enabled"] and not (values["camera_rate_hz"] > 0):
        raise ValueError(f"parameter camera_rate_hz must be > 0, got {values['camera_rate_hz']}")
    if not values["diagnostics_period_s"] > 0:
        raise ValueError(f"parameter diagnostics_period_s must be > 0, got {values['diagnostics_period_s']}")
    if not 0 <= values["tools_rate_hz"] < float("inf"):
        raise ValueError(f"parameter tools_rate_hz must be >= 0 (0: every step), got {values['tools_rate_hz']}")
    config = SimConfig(
        env_id=values["env_id"],
        env_module=values["env_module"],
        sim_id=values["sim_id"],
        seed=values["seed"],
        mode=Mode(values["mode"]),
        step_timeout_s=values["step_timeout_s"],
        timeout_policy=TimeoutPolicy(values["timeout_policy"]),
        max_timeout_republish=values["max_timeout_republish"],
        max_episode_steps=values["max_episode_steps"],
        rate_hz=values["rate_hz"],
        render_size=(values["camera_width"], values["camera_height"]) if values["camera_enabled"] else None,
        first_episode=values["first_episode"],
    )
    extra = {"camera_rate_hz": values["camera_rate_hz"], "diagnostics_period_s": values["diagnostics_period_s"],
             "tools_rate_hz": values["tools_rate_hz"], "batch_sim_ids": sim_id_list(node, "batch_sim_ids")}  # fmt: skip
    return config, extra


def create_sim_node(context: Context | None = None) -> SimNode | SimBatchNode:
    """The node the parameters ask for: a :class:`SimNode`, or a ``SimBatchNode`` when ``batch_sim_ids`` is set."""
    node = Node(NODE_NAME, context=context)
    try:
        config, extra = read_parameters(node)
        if extra["batch_sim_ids"]:
            return SimBatchNode(node, config, extra)
        return SimNode(node, config, extra)
    except BaseException:
        node.destroy_node()
        raise


class SimNode(SimShell):
    """Declares the parameters, builds the core, and connects it to topics; ``run()`` blocks until ``stop()``."""

    def __init__(self, node: Node, config: SimConfig, extra: dict[str, Any]) -> None:
        """``node``, ``config`` and ``extra`` from :func:`read_parameters` (see :func:`create_sim_node`)."""
        super().__init__(node, config)
        self.extra = extra
        self.core = SimCore(self.config)
        sim_id = self.config.sim_id
        node = self.node
        self.topics = EnvTopics(
            node,
            self.core,
            self.extra["tools_rate_hz"],
            self.extra["camera_rate_hz"],
            self.config.render_size is not None,
        )
        self.step_pub = node.create_publisher(
            Float64MultiArray,
            topics.step_topic(sim_id),
            qos_profiles.STEP_QOS,
            event_callbacks=PublisherEventCallbacks(matched=self._on_step_matched),
        )
        self.diagnostics_pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        self.reader: DirectReader[Float64MultiArray] = DirectReader(
            node, Float64MultiArray, topics.command_topic(sim_id), qos_profiles.COMMAND_QOS, raw=True
        )
        self._command_codec = RawCommandCodec(self.core.spec.action_size)
        node.create_service(Trigger, topics.reset_service(sim_id), self._on_reset)
        node.add_on_set_parameters_callback(self._on_set_parameters)
        node.create_timer(self.extra["diagnostics_period_s"], self.publish_diagnostics)
        self._encoder = RawStepCodec(self.core.spec.sizes)
        self.requests = RequestQueue(self.reader.wake)
        node.get_logger().info(
            f"{self.config.env_ref} as /pher/{sim_id} ({self.config.mode.value}, seed {self.config.seed}, "
            f"{self.config.timeout_summary}){NO_JOINT_STATES if not self.core.spec.joint_states else ''}"
        )

    # ---- parameters ---------------------------------------------------------------------------------
    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Only ``seed`` may change at run time: it seeds the next reset (service or episode end)."""
        for parameter in parameters:
            if parameter.name != "seed":
                return SetParametersResult(successful=False, reason=f"{parameter.name} is read-only at run time")
            value = parameter.value
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**32:
                return SetParametersResult(successful=False, reason=f"seed must be an int in [0, 2**32), got {value!r}")
        for parameter in parameters:
            self.requests.submit(functools.partial(self._set_seed, int(parameter.value)))
        return SetParametersResult(successful=True)

    def _set_seed(self, seed: int) -> str:
        self.core.set_seed(seed)
        return f"next reset seeded with {seed}"

    # ---- executor-thread callbacks ------------------------------------------------------------------
    def _on_reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        request = self.requests.submit(self._reset, wait_s=10.0)
        return request.answer(response)

    def _reset(self) -> str:
        record = self.core.reset()
        self._publish_records((record,))
        return f"episode {record.episode}"

    def _on_step_matched(self, info: Any) -> None:
        """A new step subscriber: re-send the current record so that it need not wait for a timeout."""
        if info.current_count_change > 0:
            self.requests.submit(self._republish_current)

    def _republish_current(self) -> str:
        self.step_pub.publish(self._encoder.encode(self.core.current))
        return "republished"

    def _diagnostic_statuses(self) -> list[DiagnosticStatus]:
        status = self.topics.status(NODE_NAME)
        drops = self.reader.drops.status(f"sim_{self.config.sim_id}", str(os.getpid()))  # command messages never taken
        return [status, drops]

    # ---- lockstep thread (SimShell) -----------------------------------------------------------------
    def _publish_current(self) -> None:
        self._publish_records((self.core.current,))

    def _run_lockstep(self) -> None:
        timeout_s = self.config.step_timeout_s
        deadline = time.monotonic() + timeout_s if timeout_s > 0 else None
        reader = self.reader
        while not self._stopping.is_set():
            wait_s = IDLE_WAIT_S if deadline is None else min(IDLE_WAIT_S, max(0.0, deadline - time.monotonic()))
            if self.topics.tools_pending:
                wait_s = min(wait_s, max(0.0, self.topics.tools_due - time.monotonic()))
            ready = reader.wait(wait_s)
            progressed = self.requests.serve()
            if not ready:
                self.topics.publish_pending_tools(time.monotonic())  # idle: the latest state, skipped by the rate limit
            while (message := reader.take()) is not None:
                outcome = self._handle(message)
                progressed |= outcome.kind in PROGRESS
            if deadline is None:
                continue
            now = time.monotonic()
            if progressed:
                deadline = now + timeout_s
            elif now >= deadline:
                outcome = self.core.on_timeout()
                self._publish_records(outcome.records)
                deadline = now + timeout_s

    def _tick(self) -> None:
        outcome = self.core.tick()
        self.log_outcome(self.config.sim_id, outcome)
        self._publish_records(outcome.records)

    def _handle(self, raw: bytes) -> Outcome:
        """A serialized command: the canonical layout is parsed directly, anything else deserialized first."""
        try:
            decoded = self._command_codec.decode(raw)
            if decoded is not None:
                outcome = self.core.handle_decoded(*decoded)
            else:
                outcome = self.core.handle_command(deserialize_message(raw, Float64MultiArray))
        except EnvResetError:
            raise  # the env cannot reset: the node ends, and a supervisor respawns it
        except Exception as error:  # defensive: no input may crash the node
            self.node.get_logger().error(f"command handling failed: {type(error).__name__}: {error}")
            return Outcome(OutcomeKind.REJECTED, detail=str(error))
        self.log_outcome(self.config.sim_id, outcome)
        if outcome.records:
            self._publish_records(outcome.records)
        return outcome

    def _publish_records(self, records: tuple[StepRecord, ...]) -> None:
        """Step records first (the hot path), then the derived topics."""
        for record in records:
            self.step_pub.publish(self._encoder.encode(record))
        self.topics.after_records(records)

    def destroy(self) -> None:
        self.core.close()
        self.node.destroy_node()
