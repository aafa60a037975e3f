"""The exit codes are defined once, in ``pher_msgs_py.exit_codes``: the supervisor's rule "never respawn a child
that exited with 2" holds only while every entry point means the same thing by 2.

Checked on the source of every package module and script: no module returns or exits with a bare integer
code, and none defines an ``EXIT_*`` constant of its own (the tool ``pher-topic`` keeps its documented
"no message" status, which is not a config error).
"""

from __future__ import annotations

import ast
from pathlib import Path

from pher_msgs_py.exit_codes import ExitCode

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("pher_msgs_py", "pher_sim_node", "pher_learner_node", "scripts")
OWN_CODES = {"pher_msgs_py/tools/topic.py": {"EXIT_ERROR", "EXIT_NO_MESSAGE"}}
"""Constants a tool may keep because they mean something other than the shared codes."""


def test_the_codes_are_the_documented_integers() -> None:
    assert (ExitCode.OK, ExitCode.FAILURE, ExitCode.CONFIG_ERROR) == (0, 1, 2)
    assert isinstance(ExitCode.CONFIG_ERROR, int)


def hard_coded_codes(source: str, name: str) -> list[str]:
    """Where ``source`` returns 2, exits with 1 or 2 as a literal, or defines an ``EXIT_*`` name."""
    found = []
    for node in ast.walk(ast.parse(source, name)):
        value: ast.expr | None = None
        if isinstance(node, ast.Return):
            value = node.value
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) in (
            "exit",
            "SystemExit",
            "_exit",
        ):
            value = node.args[0] if node.args else None
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                if isinstance(target, ast.Name) and target.id.startswith("EXIT_"):
                    found.append(f"{name}:{node.lineno} defines {target.id}")
        bare = (2,) if isinstance(node, ast.Return) else (1, 2)  # ``return 1`` is common outside exit codes
        if isinstance(value, ast.Constant) and type(value.value) is int and value.value in bare:
            found.append(f"{name}:{getattr(node, 'lineno', 0)} uses the bare code {value.value}")
    return found


def test_no_module_hard_codes_an_exit_code() -> None:
    offenders = []
    for package in PACKAGES:
        for source in sorted((ROOT / package).rglob("*.py")):
            relative = str(source.relative_to(ROOT))
            offenders += [
                line
                for line in hard_coded_codes(source.read_text(), relative)
                if not any(f"defines {own}" in line for own in OWN_CODES.get(relative, ()))
            ]
    assert offenders == []


def test_the_scan_finds_a_hard_coded_code() -> None:
    source = "EXIT_BAD = 2\ndef main():\n    if x:\n        return 2\n    sys.exit(2)\n    return 0\n"
    assert hard_coded_codes(source, "m.py") == [
        "m.py:1 defines EXIT_BAD",
        "m.py:4 uses the bare code 2",
        "m.py:5 uses the bare code 2",
    ]
