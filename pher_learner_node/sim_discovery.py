"""How the learner and policy nodes find their sims: each sim's latched spec, then its step stream or its batch's.

A node either lists its sims (``sim_ids`` / ``eval_sim_ids``) or, with no ``sim_ids``, discovers them: every
second it looks for ``/pher/<sim_id>/spec`` topics on the graph whose sim id starts with the run's prefix
(``stack.roles.run_prefix``) and watches each new one. Watching is one latched spec subscription per sim, made
once; the node's ``on_spec(sim_id, message)`` decides what to do with a spec. A batched sim (its spec names a
batch) is heard through its batch's one step-batch stream: :meth:`SimDiscovery.join_batch` keeps one
:class:`~pher_learner_node.step_codec.BatchCodec` per batch and calls ``on_new_batch(batch_id)`` with the batch's
first sim, for the node to subscribe (and, for the policy, to publish the batch's commands).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable

from rclpy.node import Node
from std_msgs.msg import String

from pher_learner_node.step_codec import BatchCodec
from pher_msgs_py import EnvSpec
from pher_msgs_py.qos_profiles import LATCHED_QOS
from pher_msgs_py.topics import sim_id_from_topic, spec_topic

DISCOVERY_PERIOD_S = 1.0
"""How often a discovering node looks at the graph for new sims."""


class SimDiscovery:
    """The spec subscriptions and batch codecs of one node (see the module docstring)."""

    def __init__(self, node: Node, on_spec: Callable[[str, String], None], prefix: str) -> None:
        self.node = node
        self.on_spec = on_spec
        self.prefix = prefix
        self.batches: dict[str, BatchCodec] = {}
        self._spec_subscriptions: dict[str, object] = {}

    def watch_all(self, sim_ids: Iterable[str]) -> None:
        for sim_id in sim_ids:
            self.watch(sim_id)

    def start_discovering(self) -> None:
        """Look at the graph every :data:`DISCOVERY_PERIOD_S` (the first look one period from now)."""
        self.node.create_timer(DISCOVERY_PERIOD_S, self.discover)

    def discover(self) -> None:
        """Watch every sim of this run whose spec topic is on the graph."""
        for topic, _types in self.node.get_topic_names_and_types():
            sim_id = sim_id_from_topic(topic)
            if sim_id is not None and topic.endswith("/spec") and sim_id.startswith(self.prefix):
                self.watch(sim_id)

    def watch(self, sim_id: str) -> None:
        """Subscribe to ``sim_id``'s latched spec, once."""
        if sim_id not in self._spec_subscriptions:
            self._spec_subscriptions[sim_id] = self.node.create_subscription(
                String, spec_topic(sim_id), functools.partial(self.on_spec, sim_id), LATCHED_QOS
            )

    def join_batch(self, spec: EnvSpec, on_new_batch: Callable[[str], None]) -> BatchCodec:
        """Add a batched sim to its batch's codec; ``on_new_batch(batch_id)`` first if it is the batch's first sim."""
        batch_id = spec.batch
        if batch_id not in self.batches:
            self.batches[batch_id] = BatchCodec(batch_id)
            on_new_batch(batch_id)
        self.batches[batch_id].add(spec)
        return self.batches[batch_id]
