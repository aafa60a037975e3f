"""The packages' layering: ``pher_msgs_py`` (the contract and the ROS tools) imports neither node package,
and ``pher_sim_node`` does not import the learner; and no package module takes part in an import circle.
Checked on the source (every ``import``, including ones inside functions and under ``TYPE_CHECKING``), so a
lazy import cannot hide a dependency or a circle.

E.g. ``pher_msgs_py.tools.bag`` importing ``pher_learner_node.learner.bag_ingest`` inside a verb would make the
message package depend on the learner, and circles such as config → agent.native_bf16 → agent.precision → config,
sim node ↔ batch node, policy export ↔ policy file, rollout ↔ env_workers or grid ↔ grid_progress can each hide
behind an import inside a function.
"""

from __future__ import annotations

import ast
from collections.abc import Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pher_msgs_py", "pher_sim_node", "pher_learner_node")
FORBIDDEN = {"pher_msgs_py": {"pher_learner_node", "pher_sim_node"}, "pher_sim_node": {"pher_learner_node"}}


def imported_packages(source: Path) -> set[str]:
    """Top-level package of every absolute import in ``source``."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(source.read_text(), str(source))):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_a_package_imports_nothing_above_it(package: str) -> None:
    sources = sorted((ROOT / package).rglob("*.py"))
    assert sources
    offenders = {
        str(source.relative_to(ROOT)): sorted(imported_packages(source) & FORBIDDEN[package]) for source in sources
    }
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_scan_sees_lazy_imports(tmp_path: Path) -> None:
    source = tmp_path / "lazy.py"
    source.write_text(
        "def f():\n    from pher_learner_node.learner.bag_ingest import x\n    import pher_sim_node.core\n"
    )
    assert imported_packages(source) == {"pher_learner_node", "pher_sim_node"}


def module_name(source: Path, root: Path = ROOT) -> str:
    """``pher_sim_node/node.py`` → ``pher_sim_node.node``; a package's ``__init__.py`` is the package."""
    parts = list(source.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def package_modules(root: Path = ROOT) -> dict[str, Path]:
    return {
        module_name(source, root): source for package in PACKAGES for source in sorted((root / package).rglob("*.py"))
    }


def imported_modules(module: str, source: Path, known: Mapping[str, Path]) -> set[str]:
    """The package modules ``source`` imports anywhere in its text (``from a import b`` is module ``a.b`` when that
    is a module, else ``a``; relative imports resolved)."""

    def known_prefix(name: str) -> str | None:
        while name and name not in known:
            name = name.rpartition(".")[0]
        return name or None

    found: set[str | None] = set()
    for node in ast.walk(ast.parse(source.read_text(), str(source))):
        if isinstance(node, ast.Import):
            found.update(known_prefix(alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".") if source.name == "__init__.py" else module.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                origin = ".".join([*base, *([node.module] if node.module else [])])
            else:
                origin = node.module or ""
            found.update(known_prefix(f"{origin}.{alias.name}") for alias in node.names)
    return {name for name in found if name is not None and name != module}


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    known = package_modules(root)
    return {module: imported_modules(module, source, known) for module, source in known.items()}


def circles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted: every import circle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        on_stack.add(module)
        for target in sorted(graph.get(module, ())):
            if target not in index:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in on_stack:
                low[module] = min(low[module], index[target])
        if low[module] == index[module]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == module:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return sorted(found)


def test_no_package_module_is_in_an_import_circle() -> None:
    graph = import_graph()
    assert len(graph) > 100 and "pher_learner_node.config" in graph["pher_learner_node.agent.precision"]
    assert circles(graph) == []


def test_the_circle_check_finds_a_circle() -> None:
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert circles({"a": {"b"}, "b": set(), "c": {"c"}}) == []


def write_package(root: Path, name: str, modules: Mapping[str, str]) -> None:
    """A package ``name`` under ``root``: an empty ``__init__.py`` and ``modules`` (file stem → source)."""
    (root / name).mkdir()
    for stem, source in {"__init__": "", **modules}.items():
        (root / name / f"{stem}.py").write_text(source)


def test_the_graph_sees_lazy_and_relative_imports(tmp_path: Path) -> None:
    write_package(tmp_path, "pher_sim_node", {
        "node": "def make():\n    from pher_sim_node.batch_node import SimBatchNode\n",
        "batch_node": "from .node import make\nfrom . import shell\n",
        "shell": "",
    })  # fmt: skip
    graph = import_graph(tmp_path)
    assert graph["pher_sim_node.node"] == {"pher_sim_node.batch_node"}
    assert graph["pher_sim_node.batch_node"] == {"pher_sim_node.node", "pher_sim_node.shell"}
    assert circles(graph) == [["pher_sim_node.batch_node", "pher_sim_node.node"]]


ROS_FREE = (
    "pher_msgs_py.topics",
    "pher_msgs_py.exit_codes",
    "pher_learner_node.config",
    "pher_learner_node.run_folder",
    "pher_learner_node.learner.core",
    "pher_learner_node.stack.supervisor",
)
"""Modules that, with every package module they import, import neither rclpy nor a message package."""
CORES = ("pher_sim_node.core", "pher_learner_node.policy.core", "pher_learner_node.step_codec")
"""The sim and policy cores and the policy's step codec: they take and return plain data and serialized bytes
(the records of ``pher_msgs_py`` encode to ``LabelledArray`` and JSON; ``pher_msgs_py.ros_messages`` alone builds
``std_msgs`` messages, for the node shells)."""


def ros_imports(source: Path) -> set[str]:
    """The ROS packages ``source`` imports anywhere in its text: rclpy and every ``*_msgs`` / ``*_srvs`` /
    ``builtin_interfaces`` package."""
    return {
        name
        for name in imported_packages(source)
        if name == "rclpy" or name.endswith(("_msgs", "_srvs")) or name == "builtin_interfaces"
    }


def ros_reached(module: str, root: Path = ROOT) -> dict[str, list[str]]:
    """The modules in ``module``'s transitive package imports (itself included) that import ROS, with what."""
    graph, known = import_graph(root), package_modules(root)
    seen: set[str] = set()
    todo = [module]
    while todo:
        current = todo.pop()
        if current not in seen:
            seen.add(current)
            todo.extend(graph[current])
    return {name: sorted(ros_imports(known[name])) for name in sorted(seen) if ros_imports(known[name])}


@pytest.mark.parametrize("module", ROS_FREE)
def test_a_ros_free_module_reaches_no_ros_import(module: str) -> None:
    assert ros_reached(module) == {}


@pytest.mark.parametrize("module", CORES)
def test_the_cores_reach_no_ros_import(module: str) -> None:
    assert ros_reached(module) == {}


def test_the_ros_check_follows_imports(tmp_path: Path) -> None:
    write_package(tmp_path, "pher_msgs_py", {
        "names": "from pher_msgs_py import records\n",
        "records": "def to_msg():\n    from std_msgs.msg import String\n",
    })  # fmt: skip
    assert ros_reached("pher_msgs_py.names", tmp_path) == {"pher_msgs_py.records": ["std_msgs"]}
