"""The documentation tells the truth about the command line and stands alone.

References: the CLI's own parser (``canopyrt.cli.build_parser``; nothing is traced), the files of
this repository, and ``.ci/run`` itself.

* Every ``canopyrt ...`` command line in a code block of a shipped Markdown file (the README,
  the experiments' pages, the package's documents) parses; a placeholder such as ``scene.toml``
  may name a missing file, but a path into ``scenes/`` or ``experiments/`` must exist.
* ``.ci/run`` runs the README's test command word for word.
* No document, docstring or comment points outside the repository, and every relative link of a
  Markdown file reaches a file of the repository.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex

import pytest

from canopyrt.cli import build_parser

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHIPPED_DIRS = ("scenes/", "experiments/")
"""Arguments starting with these name files the repository ships: they must exist."""


def markdown_files():
    """README.md and every Markdown file under canopyrt/, experiments/ and benchmarks/."""
    found = [os.path.join(ROOT, "README.md")]
    for top in ("canopyrt", "experiments", "benchmarks"):
        for d, _, files in os.walk(os.path.join(ROOT, top)):
            found += [os.path.join(d, f) for f in sorted(files) if f.endswith(".md")]
    return sorted(found)


def code_blocks(text: str):
    """``(first line number, lines)`` of each fenced (```) or 4-space indented code block."""
    lines = text.splitlines()
    blocks, i = [], 0
    while i < len(lines):
        if lines[i].lstrip().startswith("```"):
            j = i + 1
            while j < len(lines) and not lines[j].lstrip().startswith("```"):
                j += 1
            blocks.append((i + 2, lines[i + 1:j]))
            i = j + 1
            continue
        if lines[i].startswith("    ") and (i == 0 or not lines[i - 1].strip()):
            j = i
            while j < len(lines) and (lines[j].startswith("    ") or not lines[j].strip()):
                j += 1
            blocks.append((i + 1, [s[4:] for s in lines[i:j]]))
            i = j
            continue
        i += 1
    return blocks


def command_lines(text: str):
    """``(line number, argv)`` of every ``canopyrt`` command in the code blocks of ``text``:
    continuation lines joined, shell comments dropped, ``&&``, ``;`` and ``|`` split."""
    out = []
    for start, block in code_blocks(text):
        joined, first = "", None
        for k, line in enumerate(block):
            if first is None:
                first = start + k
            if line.rstrip().endswith("\\"):
                joined += line.rstrip()[:-1] + " "
                continue
            joined += line
            try:
                words = shlex.split(joined, comments=True)
            except ValueError:            # not shell (e.g. Python with an apostrophe)
                words = []
            command = []
            for w in words + ["&&"]:
                if w in ("&&", ";", "|", "||"):
                    if command and command[0] == "canopyrt":
                        out.append((first, command))
                    command = []
                else:
                    command.append(w)
            joined, first = "", None
    return out


def parse_problem(argv) -> str | None:
    """What the CLI's parser says against ``canopyrt argv[1:]``, or None when it parses (and
    every shipped path it names exists)."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser().parse_args(argv[1:])
    except SystemExit as exc:
        if exc.code not in (0, None):             # --help / --version exit 0
            return err.getvalue().strip().splitlines()[-1]
    for w in argv[1:]:
        if w.startswith(SHIPPED_DIRS) and not os.path.exists(os.path.join(ROOT, w)):
            return f"{w}: no such file in the repository"
    return None


def all_commands():
    cases = []
    for path in markdown_files():
        with open(path, encoding="utf-8") as f:
            for line, argv in command_lines(f.read()):
                cases.append(pytest.param(argv, id=f"{os.path.relpath(path, ROOT)}:{line}"))
    return cases


def test_the_readme_has_commands_to_check():
    """The extraction finds the quick start and the examples (else the next test checks nothing)."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        found = [" ".join(argv) for _, argv in command_lines(f.read())]
    assert "canopyrt run scenes/quickstart.toml" in found
    assert sum(a.startswith("canopyrt run ") for a in found) >= 5
    assert any(a.startswith("canopyrt experiment ") for a in found)
    assert any(a.startswith("canopyrt fit ") for a in found)


@pytest.mark.parametrize("argv", all_commands())
def test_documented_command_parses(argv):
    problem = parse_problem(argv)
    assert problem is None, f"`{shlex.join(argv)}`: {problem}"


def test_the_checker_catches_a_wrong_example():
    """The check above can fail: commands the CLI rejects, or a shipped path that is not there."""
    page = "\n".join([
        "```bash",
        "canopyrt run scene.toml --photons 1.5          # not a whole number",
        "pip install . && canopyrt run scenes/none.toml",
        "canopyrt plan scene.toml \\",
        "    --no-such-option",
        "canopyrt run scene.toml --photons 2.5e6 # fine",
        "```",
        "",
        "    canopyrt experiment",
        "",
    ])
    found = command_lines(page)
    assert [line for line, _ in found] == [2, 3, 4, 6, 9]
    problems = [parse_problem(argv) for _, argv in found]
    assert "whole number" in problems[0]
    assert "scenes/none.toml: no such file" in problems[1]
    assert "unrecognized arguments: --no-such-option" in problems[2]
    assert problems[3] is None
    assert "required" in problems[4]


def readme_test_command() -> str:
    """The second command of the README's quick start (the one that runs the tests)."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    quick = text.split("## Quick start", 1)[1]
    _, block = code_blocks(quick)[0]
    commands = [line for line in block if line.strip()]
    assert len(commands) == 2, "the quick start is exactly two commands"
    return commands[1].strip()


def test_ci_runs_the_readme_test_command():
    command = readme_test_command()
    assert "pytest" in command
    with open(os.path.join(ROOT, ".ci", "run"), encoding="utf-8") as f:
        ci = [line.strip() for line in f if not line.lstrip().startswith("#")]
    runs = [line for line in ci if line == command or line.startswith(command + " || exit")]
    assert runs, f".ci/run does not run the README's test command `{command}`"


OUTSIDE = re.compile(r"\.\./shared|shared/(design|reference)/")


def repository_text_files():
    for top in ("README.md", "pyproject.toml", "canopyrt", "tests", "benchmarks", "experiments",
                "scenes", ".ci"):
        path = os.path.join(ROOT, top)
        if os.path.isfile(path):
            yield path
        for d, _, files in os.walk(path):
            for f in files:
                if f.endswith((".py", ".md", ".toml", ".txt", ".csv")) or d.endswith(".ci"):
                    yield os.path.join(d, f)


def test_nothing_points_outside_the_repository():
    me = os.path.abspath(__file__)
    offenders = []
    for path in repository_text_files():
        if os.path.abspath(path) == me:
            continue
        with open(path, encoding="utf-8", errors="replace") as f:
            for k, line in enumerate(f, 1):
                if OUTSIDE.search(line):
                    offenders.append(f"{os.path.relpath(path, ROOT)}:{k}: {line.strip()}")
    assert not offenders, "documents outside the repository are cited:\n" + "\n".join(offenders)


LINK = re.compile(r"\]\(([^)\s]+)\)")


def test_markdown_links_stay_in_the_repository():
    broken = []
    for path in markdown_files():
        with open(path, encoding="utf-8") as f:
            for k, line in enumerate(f, 1):
                for target in LINK.findall(line):
                    if re.match(r"[a-z]+:", target) or target.startswith("#"):
                        continue                      # a URL (doi:, https:) or an anchor
                    resolved = os.path.normpath(os.path.join(os.path.dirname(path), target.split("#")[0]))
                    inside = resolved.startswith(ROOT + os.sep)
                    if not inside or not os.path.exists(resolved):
                        broken.append(f"{os.path.relpath(path, ROOT)}:{k}: {target}")
    assert not broken, "links that leave the repository or lead nowhere:\n" + "\n".join(broken)
