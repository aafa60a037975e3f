"""DDS-free parts of RosGoalEnv."""

from __future__ import annotations

from types import SimpleNamespace

from pher_sim_node.gym_client import qualified_node_name


def test_endpoint_without_a_discovered_node_name_is_skipped() -> None:
    """Endpoints whose node name is not discovered yet are skipped (the caller polls until the name is known),
    so RosGoalEnv.reset(seed=...) never builds ``_NODE_NAMESPACE_UNKNOWN_/_NODE_NAME_UNKNOWN_/set_parameters``
    and waits 30 s for a service that cannot exist."""
    unknown = SimpleNamespace(node_name="_NODE_NAME_UNKNOWN_", node_namespace="_NODE_NAMESPACE_UNKNOWN_")
    named = SimpleNamespace(node_name="pher_sim_node", node_namespace="/")
    assert qualified_node_name([unknown]) is None
    assert qualified_node_name([unknown, named]) == "/pher_sim_node"
    assert qualified_node_name([SimpleNamespace(node_name="sim_a", node_namespace="/robots")]) == "/robots/sim_a"
    assert qualified_node_name([]) is None
