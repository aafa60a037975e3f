"""Counting every message a subscription never received: publication sequence numbers and rmw QoS events.

**Why not the QoS event alone.** rclpy offers a ``message_lost`` subscription event (``SubscriptionEventCallbacks``),
which rmw_fastrtps maps to Fast DDS' ``on_sample_lost``. Measured with rmw_fastrtps_cpp (Fast DDS 2.14, shared
memory and UDPv4, reliable and best effort, keep_last 10, a reader 2 ms per message against a 2000-message
burst): the reader missed 1956 of 2000 messages and the event fired 0 times. Samples a keep_last reader
history overwrites, or a keep_last writer drops before a slow reliable reader got them, are not "lost" for
Fast DDS. So the nodes register the event (it counts what the rmw does report) *and* count exactly from the
sequence numbers, which the rmw gives with every message (``publication_sequence_number`` of the message
info; rmw_fastrtps numbers each writer's samples 1, 2, 3, …).

**Sequence gaps** (:class:`SequenceGaps`): a message numbered ``n`` after ``m`` with ``n > m + 1`` means
``n - m - 1`` messages of that publisher were never received. A number not above the last one starts a new
run (a new publisher: a respawned node; or a latched sample delivered again): no gap is counted across it.
Messages published before the first one received are not counted (a volatile reader never gets them). The
count is exact for a topic with one publisher at a time, which is every topic of this stack; with several
concurrent publishers the numbers interleave and the counter shows many ``publisher_runs``.

**Step id gaps** (:class:`StepIdGaps`), where no message info is available: rclpy's C++ ``EventsExecutor``
(the learner's) calls a subscription's callback with the message only (a two-argument callback fails with
"SystemError: null argument to internal routine"). Step records carry ``(episode, step)``, so the learner
counts the records missing between two it received: within an episode ``k - j - 1``; across episodes the
rest of the earlier one (to ``episode_steps``, unless its closing record arrived), the whole episodes in
between, and the start of the later one. A lost lockstep *republish* (a duplicate record) is not counted:
it carried nothing new. Going back, or jumping ahead more than :data:`MAX_EPISODE_JUMP` episodes, is a new
run of the sim (respawned or re-seeded): no gap is counted across it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

SEQUENCE_KEY = "publication_sequence_number"
DROPS_STATUS_SUFFIX = ": dropped messages"
"""Suffix of the /diagnostics status name carrying a node's drop counts (one ``KeyValue`` per topic)."""


@dataclass
class SequenceGaps:
    """See the module docstring; ``observe`` every received message's sequence number."""

    received: int = 0
    lost: int = 0
    publisher_runs: int = 0
    without_sequence: int = 0
    last: int | None = None

    def observe(self, sequence: int | None) -> int:
        """Count one received message; returns how many it shows lost just before it."""
        self.received += 1
        if not sequence:  # None or 0: the rmw gave no number
            self.without_sequence += 1
            return 0
        last, self.last = self.last, sequence
        if last is None or sequence <= last:
            self.publisher_runs += 1
            return 0
        gap = sequence - last - 1
        self.lost += gap
        return gap


MAX_EPISODE_JUMP = 10_000
"""A sim whose episode ids jump further ahead than this restarted (run_stack's respawn stride is 1,000,000)."""


@dataclass
class StepIdGaps:
    """See the module docstring; ``observe`` every step record received from one sim, in arrival order."""

    episode_steps: int
    """T: an episode's records are steps 0..T (the spec's ``max_episode_steps``)."""
    lost: int = 0
    received: int = 0
    runs: int = 0
    last: tuple[int, int, bool] | None = None

    def observe(self, episode: int, step: int, done: bool) -> int:
        self.received += 1
        last, self.last = self.last, (episode, step, done)
        if last is None:
            self.runs += 1
            return 0
        last_episode, last_step, last_done = last
        if (episode, step) <= (last_episode, last_step) or episode - last_episode > MAX_EPISODE_JUMP:
            if (episode, step) != (last_episode, last_step):
                self.runs += 1  # a new run of the sim (a republish of the same record is no gap either)
            return 0
        if episode == last_episode:
            gap = step - last_step - 1
        else:
            rest = 0 if last_done else max(0, self.episode_steps - last_step)
            gap = rest + (episode - last_episode - 1) * (self.episode_steps + 1) + step
        self.lost += gap
        return gap


@dataclass
class DropCounters:
    """Per topic: sequence gaps, and the rmw's ``message_lost`` event counts."""

    gaps: dict[str, SequenceGaps] = field(default_factory=dict)
    step_gaps: dict[str, StepIdGaps] = field(default_factory=dict)
    lost_events: dict[str, int] = field(default_factory=dict)

    def observe(self, topic: str, info: object) -> int:
        """Count a message from its rmw message info (the dict rclpy passes); returns the gap it shows."""
        sequence = info.get(SEQUENCE_KEY) if isinstance(info, dict) else None
        counter = self.gaps.get(topic)
        if counter is None:
            counter = self.gaps[topic] = SequenceGaps()
        return counter.observe(int(sequence) if sequence is not None else None)

    def observe_step(self, topic: str, episode_steps: int, episode: int, step: int, done: bool) -> int:
        """Count a step record by its ids (:class:`StepIdGaps`); returns the gap it shows."""
        counter = self.step_gaps.get(topic)
        if counter is None:
            counter = self.step_gaps[topic] = StepIdGaps(episode_steps)
        return counter.observe(episode, step, done)

    def on_message_lost(self, topic: str, total_count_change: int) -> None:
        self.lost_events[topic] = self.lost_events.get(topic, 0) + int(total_count_change)

    def dropped(self) -> dict[str, int]:
        """Messages never received per topic: the largest of the counts (they see the same losses)."""
        topics = sorted(set(self.gaps) | set(self.step_gaps) | set(self.lost_events))
        return {
            t: max(
                self.gaps[t].lost if t in self.gaps else 0,
                self.step_gaps[t].lost if t in self.step_gaps else 0,
                self.lost_events.get(t, 0),
            )
            for t in topics
        }

    @property
    def total(self) -> int:
        return sum(self.dropped().values())

    def status(self, node_name: str, instance: str) -> DiagnosticStatus:
        """The /diagnostics status: name ``<node>: dropped messages``, ``hardware_id`` the instance (e.g. pid)."""
        values = [KeyValue(key=topic, value=str(n)) for topic, n in self.dropped().items()]
        received = {t: g.received for t, g in self.step_gaps.items()} | {t: g.received for t, g in self.gaps.items()}
        values += [KeyValue(key=f"{t} (received)", value=str(n)) for t, n in received.items()]
        values += [KeyValue(key=f"{t} (rmw message_lost events)", value=str(n)) for t, n in self.lost_events.items()]
        total = self.total
        return DiagnosticStatus(
            level=DiagnosticStatus.OK if total == 0 else DiagnosticStatus.WARN,
            name=f"{node_name}{DROPS_STATUS_SUFFIX}",
            hardware_id=instance,
            message=f"{total} messages never received",
            values=values,
        )


def drops_from_status(status: DiagnosticStatus) -> tuple[str, dict[str, int]] | None:
    """``(node name, {topic: dropped})`` from a status written by :meth:`DropCounters.status`, else None."""
    if not status.name.endswith(DROPS_STATUS_SUFFIX):
        return None
    counts: dict[str, int] = {}
    for value in status.values:
        if value.key.endswith(")"):
            continue
        try:
            counts[value.key] = int(value.value)
        except ValueError:
            continue
    return status.name.removesuffix(DROPS_STATUS_SUFFIX), counts
