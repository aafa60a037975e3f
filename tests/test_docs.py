"""The manual holds together: its links resolve, the commands the README names answer ``--help``, its lines are short.

* Every relative link and image in every tracked ``*.md`` points at a file or folder of the repository, and
  every ``#anchor`` names a heading of the target file (GitHub's slugs: lower case, punctuation dropped,
  spaces to hyphens, ``-1``, ``-2`` … for repeats). Links inside code spans and fenced blocks are not links.
* Every ``scripts/*.py`` and ``pher-*`` command named in a table of README.md exits 0 on ``--help``
  (``pher-*`` resolved through ``[project.scripts]`` of pyproject.toml to its module's ``main``).
* No README line is longer than 300 characters.
* The checker itself finds a broken file link and a broken anchor in a temporary markdown file, and the help
  check (every command in one interpreter, so torch is imported once) names a command that exits nonzero, prints
  no usage line or cannot import.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MAX_README_LINE = 300

_FENCE = re.compile(r"^\s*(```|~~~)")
_CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1")
_LINK = re.compile(r"!?\[(?:[^\]\\]|\\.)*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_HEADING = re.compile(r"^\s{0,3}(#{1,6})\s+(.*?)\s*#*\s*$")
_EXTERNAL = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


def _prose_lines(text: str) -> list[tuple[int, str]]:
    """``(line number, line)`` outside fenced code blocks, with inline code spans blanked."""
    lines, fenced = [], False
    for number, line in enumerate(text.splitlines(), start=1):
        if _FENCE.match(line):
            fenced = not fenced
            continue
        if not fenced:
            lines.append((number, _CODE_SPAN.sub("", line)))
    return lines


def github_slug(heading: str) -> str:
    """GitHub's anchor for a heading's text: markup and punctuation dropped, lower case, spaces to hyphens."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link keeps its text
    text = text.replace("`", "").lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """Every heading anchor of a markdown file, repeats numbered as GitHub numbers them."""
    seen: dict[str, int] = {}
    result = set()
    fenced = False
    for line in path.read_text(encoding="utf-8").splitlines():
        if _FENCE.match(line):
            fenced = not fenced
            continue
        match = None if fenced else _HEADING.match(line)
        if match:
            slug = github_slug(match.group(2))
            count = seen.get(slug, 0)
            seen[slug] = count + 1
            result.add(slug if count == 0 else f"{slug}-{count}")
    return result


def broken_links(path: Path, root: Path) -> list[str]:
    """``file:line: target (why)`` for each relative link of ``path`` that does not resolve under ``root``."""
    problems = []
    for number, line in _prose_lines(path.read_text(encoding="utf-8")):
        for match in _LINK.finditer(line):
            target = match.group(1)
            if _EXTERNAL.match(target):
                continue
            file_part, _, anchor = target.partition("#")
            resolved = (path.parent / file_part).resolve() if file_part else path.resolve()
            where = f"{path.relative_to(root)}:{number}: {target}"
            if not resolved.is_relative_to(root.resolve()):
                problems.append(f"{where} (outside the repository)")
            elif not resolved.exists():
                problems.append(f"{where} (no such file)")
            elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
                problems.append(f"{where} (no heading with anchor #{anchor})")
    return problems


def tracked_markdown() -> list[Path]:
    listed = subprocess.run(["git", "ls-files", "*.md"], cwd=REPO, capture_output=True, text=True, check=True)
    files = [REPO / name for name in listed.stdout.split()]
    untracked = subprocess.run(["git", "ls-files", "--others", "--exclude-standard", "*.md"], cwd=REPO,
                               capture_output=True, text=True, check=True)  # fmt: skip
    return sorted({*files, *(REPO / name for name in untracked.stdout.split())})


def test_every_relative_link_and_anchor_resolves() -> None:
    problems = [problem for path in tracked_markdown() for problem in broken_links(path, REPO)]
    assert not problems, "broken links:\n" + "\n".join(problems)


def test_the_checker_finds_a_broken_file_link_and_a_broken_anchor(tmp_path: Path) -> None:
    (tmp_path / "other.md").write_text("# Other page\n\n## A `code` heading: with punctuation!\n")
    page = tmp_path / "page.md"
    page.write_text(
        "# Page\n\n"
        "[fine](other.md) [fine anchor](other.md#a-code-heading-with-punctuation) [self](#page)\n"
        "[gone](missing.md) and ![gone picture](pictures/none.png)\n"
        "[bad anchor](other.md#no-such-heading)\n"
        "`[in code](nowhere.md)` and [web](https://example.org/x.md)\n"
        "```\n[in a fence](nowhere.md)\n```\n"
    )
    problems = broken_links(page, tmp_path)
    assert problems == [
        "page.md:4: missing.md (no such file)",
        "page.md:4: pictures/none.png (no such file)",
        "page.md:5: other.md#no-such-heading (no heading with anchor #no-such-heading)",
    ]


def test_github_slugs() -> None:
    assert github_slug("FetchSlide-v4 hindsight-weighting ablation") == "fetchslide-v4-hindsight-weighting-ablation"
    assert github_slug("Grids on a Ray cluster") == "grids-on-a-ray-cluster"
    assert github_slug("`pher-topic shm-clean`: stale files (/dev/shm)") == "pher-topic-shm-clean-stale-files-devshm"


def _readme_table_commands() -> list[str]:
    """``scripts/x.py`` and ``pher-x`` named in code spans of README.md's table rows, in order, once each."""
    names: list[str] = []
    for line in (REPO / "README.md").read_text(encoding="utf-8").splitlines():
        if not line.lstrip().startswith("|"):
            continue
        for span in _CODE_SPAN.finditer(line):
            for name in re.findall(r"(?<![\w/])(scripts/[\w]+\.py|pher-[a-z][a-z-]*[a-z])\b", span.group(0)):
                if name not in names:
                    names.append(name)
    return names


_HELP_RUNNER = r"""
import contextlib, importlib, io, json, os, runpy, sys
results = {}
for name, target in json.loads(sys.argv[1]):
    out, err, saved = io.StringIO(), io.StringIO(), list(sys.path)
    sys.argv = [name, "--help"]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                if target.endswith(".py"):
                    sys.path.insert(0, os.path.dirname(target))  # as ``python scripts/x.py`` puts it first
                    runpy.run_path(target, run_name="__main__")
                    code = 0
                else:
                    module, _, function = target.partition(":")
                    code = getattr(importlib.import_module(module), function)()
            except SystemExit as done:
                code = done.code
    except BaseException as error:  # an import error or a crash: exit 1 with its message, as the interpreter does
        code = 1
        err.write(f"{type(error).__name__}: {error}")
    finally:
        sys.path[:] = saved
    code = 0 if code is None else code if isinstance(code, int) else 1
    results[name] = {"code": code, "stdout": out.getvalue(), "stderr": err.getvalue()}
sys.__stdout__.write(json.dumps(results))
"""
"""Runs each command's ``--help`` in ONE interpreter (torch is imported once, not once per command): a script as
``__main__`` through runpy with its folder first on ``sys.path``, an entry point as ``sys.exit(main())`` would;
prints ``{name: {code, stdout, stderr}}`` as JSON."""


def _help_target(name: str) -> str:
    """The script's path, or the ``module:function`` of a ``pher-*`` command's entry point."""
    if name.startswith("scripts/"):
        return str(REPO / name)
    with open(REPO / "pyproject.toml", "rb") as handle:
        entry_points: dict[str, str] = tomllib.load(handle)["project"]["scripts"]
    if name not in entry_points:
        pytest.fail(f"README names {name}, which is not in pyproject's [project.scripts]")
    return entry_points[name]


README_COMMANDS = _readme_table_commands()


def test_the_readme_names_commands() -> None:
    assert any(name.startswith("scripts/") for name in README_COMMANDS)
    assert any(name.startswith("pher-") for name in README_COMMANDS)


def help_problems(commands: list[tuple[str, str]]) -> list[str]:
    """``name: why`` for each ``(name, script path or module:function)`` that does not exit 0 on ``--help`` or
    prints no usage line."""
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    done = subprocess.run([sys.executable, "-c", _HELP_RUNNER, json.dumps(commands)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, f"the --help runner failed:\n{done.stderr[-3000:]}"
    results: dict[str, dict[str, str | int]] = json.loads(done.stdout)
    problems = []
    for name, _ in commands:
        result = results[name]
        if result["code"] != 0:
            problems.append(f"{name} --help exited {result['code']}:\n{str(result['stderr'])[-2000:]}")
        elif "usage" not in str(result["stdout"]).lower():
            problems.append(f"{name} --help printed no usage line:\n{str(result['stdout'])[:500]}")
    return problems


def test_every_readme_command_answers_help() -> None:
    problems = help_problems([(name, _help_target(name)) for name in README_COMMANDS])
    assert not problems, "\n".join(problems)


def test_the_help_check_finds_a_failing_command(tmp_path: Path) -> None:
    """A script that exits 2 on ``--help``, one that prints no usage, one that cannot import and an entry point
    that returns a nonzero code are each named; a good script and entry point between them are not."""
    bad = {"exits": "import sys\nsys.exit(2)\n", "silent": "print('hello')\n",
           "broken": "import no_such_module_anywhere\n"}  # fmt: skip
    for stem, text in bad.items():
        (tmp_path / f"{stem}.py").write_text(text)
    problems = help_problems([
        ("scripts/compare.py", str(REPO / "scripts" / "compare.py")),
        *((f"scripts/{stem}.py", str(tmp_path / f"{stem}.py")) for stem in bad),
        ("pher-topic", _help_target("pher-topic")),
        ("returns-nonzero", "os:getpid"),  # an entry point's return value is its exit code
    ])  # fmt: skip
    assert [problem.split(" ", 1)[0] for problem in problems] == [
        "scripts/exits.py", "scripts/silent.py", "scripts/broken.py", "returns-nonzero"]  # fmt: skip
    assert "exited 2" in problems[0] and "no usage line" in problems[1]
    assert "exited 1" in problems[2] and "no_such_module_anywhere" in problems[2]


def test_readme_lines_are_short() -> None:
    long_lines = [
        f"README.md:{number}: {len(line)} characters"
        for number, line in enumerate((REPO / "README.md").read_text(encoding="utf-8").splitlines(), start=1)
        if len(line) > MAX_README_LINE
    ]
    assert not long_lines, "\n".join(long_lines)
