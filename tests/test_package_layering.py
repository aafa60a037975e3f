"""The packages' layering: ``pher_msgs_py`` (the contract and the ROS tools) imports neither node package,
and ``pher_sim_node`` does not import the learner. Checked on the source (every ``import``, including ones
inside functions), so a lazy import cannot hide a dependency.

Regression: ``pher_msgs_py.tools.bag`` imported ``pher_learner_node.learner.bag_ingest`` inside its ``episodes``
verb, so the message package depended on the learner.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"pher_msgs_py": {"pher_learner_node", "pher_sim_node"}, "pher_sim_node": {"pher_learner_node"}}


def imported_packages(source: Path) -> set[str]:
    """Top-level package of every absolute import in ``source``."""
    found = set()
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
