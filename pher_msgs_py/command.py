"""The joint command: the policy's answer to step ``(episode, step)`` of one sim.

``std_msgs/Float64MultiArray`` with labelled segments ``episode``, ``step``, ``action``. The action is the
task's actuator command (Fetch: gripper displacement x, y, z and finger command; Hand: 20 actuator
position targets), each in the bounds the spec announces. Decoding checks structure, integer ids and
finiteness; the bounds are checked by :meth:`pher_msgs_py.spec.EnvSpec.check_action`.
"""

from __future__ import annotations

from dataclasses import dataclass

from pher_msgs_py import labelled
from pher_msgs_py.labelled import FloatArray, LabelledArray, MultiArray

RECORD = "JointCommand"


@dataclass(frozen=True, eq=False)
class JointCommand:
    """Action for step ``step`` of episode ``episode``."""

    episode: int
    step: int
    action: FloatArray

    def __post_init__(self) -> None:
        labelled.check_integer_field(RECORD, "episode", self.episode)
        labelled.check_integer_field(RECORD, "step", self.step)
        action = labelled.as_vector(RECORD, "action", self.action)
        labelled.require_finite(RECORD, "action", action)
        object.__setattr__(self, "action", action)

    def to_labelled(self) -> LabelledArray:
        """The ``Float64MultiArray`` fields (:func:`pher_msgs_py.ros_messages.to_msg` makes the message)."""
        return labelled.encode([("episode", [self.episode]), ("step", [self.step]), ("action", self.action)])

    @classmethod
    def from_msg(cls, message: MultiArray, action_size: int | None = None) -> JointCommand:
        segments = labelled.decode(message, RECORD, [("episode", 1), ("step", 1), ("action", action_size)])
        for name in ("episode", "step", "action"):
            labelled.require_finite(RECORD, name, segments[name])
        return cls(
            episode=labelled.integer_value(RECORD, "episode", float(segments["episode"][0])),
            step=labelled.integer_value(RECORD, "step", float(segments["step"][0])),
            action=segments["action"],
        )
