"""The code in README.md and docs/*.md runs, and shows what it prints.

The conventions (docs/index.md, "Code on these pages", states them for writers):

- Every ```python block of a page runs, in order, in one namespace per page, from the
  repository root. A page is one test, and a failure names the page, the block's number
  and line and its first line of code.
- A ```output block directly after a python block (nothing but blank lines between them)
  is what that block prints: the block's stdout must match it line by line (the amount of
  whitespace between words may differ), ``...`` standing for any text, integers equal and
  decimals equal to a relative 1e-3 or to one unit of the last digit shown. An output
  block anywhere else fails.
- A python block that cannot run here (several hosts, a device mesh larger than one
  device) is marked by an HTML comment on the line before it,
  ``<!-- docs-test: skip REASON -->``. The reason is required, and a page whose python
  blocks are all marked fails: every page that shows Python runs some of it.
- Signatures and tables are ```text blocks, not python ones.
- ```bash blocks: each must pass ``bash -n``; every command must start with a known program
  (`COMMANDS` below, or an installed command of pyproject.toml's ``[project.scripts]``); a
  ``python FILE`` must name an existing file, and every ``--option`` given to an example
  script or an installed command must appear in its ``--help``; ``pip install`` must name
  extras that pyproject.toml defines. Nothing is installed and no long command runs.
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import hypothesis
import jax
import pytest
import tomllib

import lie

ROOT = Path(__file__).resolve().parents[1]
PAGES = ["README.md", *sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([\w+-]*)\s*$")
SKIP = re.compile(r"^<!--\s*docs-test:\s*skip\b(.*?)-->\s*$")
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")
# Runnable python blocks a page must keep (the README: one example per package), and the
# most python blocks all pages together may mark skip.
MIN_RUNNABLE = {"README.md": 3, "docs/validation.md": 1, "docs/splines.md": 1}
MAX_SKIPPED = 2
# Programs a ```bash block may start with, besides the installed commands.
COMMANDS = {
    "pip",
    "python",
    "python3",
    "pytest",
    "ruff",
    "mypy",
    "mkdocs",
    "git",
    "cd",
    "source",
    ".",
}


@dataclass
class Block:
    """A fenced block of a page: its language, first line number, text and markers."""

    lang: str
    line: int
    text: str
    skip: str | None  # the reason given by a skip marker, "" when it gives none
    output: Block | None = None  # a ```output block right after it

    @property
    def first_line(self) -> str:
        return next((s.strip() for s in self.text.splitlines() if s.strip()), "")


def parse_blocks(text: str) -> list[Block]:
    """The fenced blocks of a markdown text, output blocks attached to their python block."""
    blocks: list[Block] = []
    lines = text.splitlines()
    i = 0
    gap_since_block: bool | None = None  # only blank lines since the last block closed
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match:
            if lines[i].strip() and gap_since_block:
                gap_since_block = False
            i += 1
            continue
        start = i
        j = i + 1
        while j < len(lines) and lines[j].rstrip() != "```":
            j += 1
        body = "\n".join(lines[start + 1 : j]) + "\n"
        previous = next((s for s in reversed(lines[:start]) if s.strip()), "")
        marker = SKIP.match(previous.strip())
        block = Block(match.group(1), start + 1, body, marker.group(1).strip() if marker else None)
        if block.lang == "output" and blocks and blocks[-1].lang == "python" and gap_since_block:
            blocks[-1].output = block
        else:
            blocks.append(block)
        gap_since_block = True
        i = j + 1
    return blocks


def _line_pattern(expected: str) -> str:
    """A regex for one expected line: each number a group, ``...`` any text."""
    words = []
    for word in expected.split():
        pieces = []
        for token in re.findall(NUMBER.pattern + r"|\.\.\.|.", word):
            if token == "...":
                pieces.append(".*?")
            elif NUMBER.fullmatch(token):
                pieces.append(f"({NUMBER.pattern})")
            else:
                pieces.append(re.escape(token))
        words.append("".join(pieces))
    return r"\s*" + r"\s+".join(words) + r"\s*"


def _line_matches(expected: str, actual: str) -> bool:
    match = re.fullmatch(_line_pattern(expected), actual)
    if not match:
        return False
    wanted = NUMBER.findall(expected.replace("...", " "))
    return all(_number_matches(w, g) for w, g in zip(wanted, match.groups(), strict=True))


def _number_matches(expected: str, actual: str) -> bool:
    """Integers exactly; decimals to a relative 1e-3 or one unit of the last digit shown."""
    if re.fullmatch(r"[-+]?\d+", expected):
        return re.fullmatch(r"[-+]?\d+", actual) is not None and int(actual) == int(expected)
    mantissa, _, exponent = expected.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    unit = 10.0 ** (int(exponent or 0) - decimals)
    want, got = float(expected), float(actual)
    return abs(got - want) <= max(1e-3 * abs(want), unit * (1 + 1e-9))


def output_matches(expected: str, actual: str) -> bool:
    """Whether printed text matches an ```output block (see the module docstring)."""
    want = [s for s in expected.strip().splitlines()]
    have = [s for s in actual.strip().splitlines()]
    return len(want) == len(have) and all(
        _line_matches(w, h) for w, h in zip(want, have, strict=True)
    )


def _python_blocks(page: str) -> list[Block]:
    return [
        b for b in parse_blocks((ROOT / page).read_text(encoding="utf-8")) if b.lang == "python"
    ]


def _page_params() -> list:
    """The pages with python blocks; the README's (the longest) runs apart from the rest."""
    return [
        pytest.param(p, marks=pytest.mark.xdist_group("docs-readme")) if p == "README.md" else p
        for p in PAGES
        if _python_blocks(p)
    ]


@pytest.mark.parametrize("page", _page_params())
def test_python_blocks_run(page, monkeypatch):
    blocks = _python_blocks(page)
    unreasoned = [b.line for b in blocks if b.skip == ""]
    assert not unreasoned, f"{page}: skip markers without a reason at lines {unreasoned}"
    runnable = [b for b in blocks if b.skip is None]
    assert runnable, f"{page}: every python block is marked skip"
    monkeypatch.chdir(ROOT)
    namespace: dict = {"__name__": f"docs:{page}"}
    x64, checks = jax.config.jax_enable_x64, lie.checks.is_enabled()
    profile = _hypothesis_profile()
    # A reader's defaults: x64 off (a page may switch it on for itself), rank promotion
    # allowed, hypothesis's own default settings (its deadline included; derandomised so
    # that the test is repeatable).
    jax.config.update("jax_enable_x64", False)
    if profile is not None:
        hypothesis.settings.register_profile("docs", derandomize=True)
        hypothesis.settings.load_profile("docs")
    try:
        with jax.numpy_rank_promotion("allow"):
            _run_blocks(page, blocks, namespace)
    finally:
        jax.config.update("jax_enable_x64", x64)
        (lie.checks.enable if checks else lie.checks.disable)()
        if profile is not None:
            hypothesis.settings.load_profile(profile)


def _hypothesis_profile() -> str | None:
    """The suite's hypothesis profile, when hypothesis can say which it is."""
    current = getattr(getattr(hypothesis, "settings", None), "get_current_profile_name", None)
    return current() if current is not None else None


def _run_blocks(page: str, blocks: list[Block], namespace: dict) -> None:
    for number, block in enumerate(blocks, 1):
        if block.skip is not None:
            continue
        where = f"{page}, block {number} (line {block.line}: {block.first_line!r})"
        stdout = io.StringIO()
        try:
            code = compile(block.text, f"{ROOT / page}:block{number}", "exec")
            with contextlib.redirect_stdout(stdout):
                exec(code, namespace)
        except Exception as err:
            raise AssertionError(f"{where} raised {type(err).__name__}: {err}") from err
        if block.output is not None:
            assert output_matches(block.output.text, stdout.getvalue()), (
                f"{where} printed\n{stdout.getvalue()}\nwhich does not match the output "
                f"block at line {block.output.line}:\n{block.output.text}"
            )


def test_pages_keep_their_code():
    """Converting blocks to text or marking them skip cannot empty the pages unnoticed."""
    runnable = {p: sum(b.skip is None for b in _python_blocks(p)) for p in PAGES}
    for page, least in MIN_RUNNABLE.items():
        assert runnable[page] >= least, f"{page}: {runnable[page]} runnable python blocks"
    skipped = {
        p: len(_python_blocks(p)) - n for p, n in runnable.items() if len(_python_blocks(p)) > n
    }
    assert sum(skipped.values()) <= MAX_SKIPPED, f"python blocks marked skip: {skipped}"


def test_output_blocks_follow_python_blocks():
    orphans = [
        f"{page}, line {b.line}"
        for page in PAGES
        for b in parse_blocks((ROOT / page).read_text(encoding="utf-8"))
        if b.lang == "output"
    ]
    assert not orphans, f"output blocks not directly after a python block: {orphans}"


@cache
def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))


def _installed_commands() -> dict[str, str]:
    return dict(_pyproject()["project"].get("scripts", {}))


@cache
def _help(program: tuple[str, ...]) -> str:
    run = subprocess.run(
        [*program, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120, check=False
    )
    assert run.returncode == 0, f"{' '.join(program)} --help failed:\n{run.stderr}"
    return run.stdout


# Prints each script's --help in one process (one import of jax for all of them).
HELP_DRIVER = """
import contextlib, io, os, runpy, sys
for script in sys.argv[1:]:
    sys.argv = [script, "--help"]
    sys.path.insert(0, os.path.dirname(os.path.abspath(script)))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        try:
            runpy.run_path(script, run_name="__main__")
        except SystemExit:
            pass
    print(f"<<<{script}>>>" + out.getvalue())
"""


@cache
def _script_helps() -> dict[str, str]:
    """The --help text of every example script a bash block passes options to."""
    scripts = sorted(
        {
            words[1]
            for _, block in _bash_blocks()
            for words in _commands(block.text)
            if words[0] in ("python", "python3")
            and len(words) > 2
            and not words[1].startswith("-")
            and (ROOT / words[1]).is_file()
            and any(w.startswith("--") for w in words[2:])
        }
    )
    run = subprocess.run(
        [sys.executable, "-c", HELP_DRIVER, *scripts],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert run.returncode == 0, f"--help of {scripts} failed:\n{run.stderr}"
    parts = re.split(r"<<<(.+?)>>>", run.stdout)[1:]
    return dict(zip(parts[0::2], parts[1::2], strict=True))


def _entry_point(spec: str) -> tuple[str, ...]:
    module, _, func = spec.partition(":")
    call = f"import sys; sys.argv[0] = {module!r}; from {module} import {func} as f; sys.exit(f())"
    return (sys.executable, "-c", call)


def _commands(block: str) -> list[list[str]]:
    """The simple commands of a bash block: continuations joined, comments dropped."""
    text = block.replace("\\\n", " ")
    commands = []
    for line in text.splitlines():
        words = shlex.split(line, comments=True)
        command: list[str] = []
        for word in [*words, "&&"]:
            if word in ("&&", "||", ";", "|"):
                if command:
                    commands.append(command)
                command = []
            else:
                command.append(word)
    return commands


def _check_command(words: list[str]) -> list[str]:
    """What is wrong with one documented command (empty when nothing is)."""
    program, args = words[0], words[1:]
    scripts = _installed_commands()
    if program not in COMMANDS and program not in scripts:
        return [f"unknown program {program!r} (tests/test_docs.py COMMANDS)"]
    problems: list[str] = []
    options = [a.split("=", 1)[0] for a in args if a.startswith("--")]
    target: tuple[str, ...] | None = None
    if program in ("python", "python3") and args and not args[0].startswith("-"):
        script = ROOT / args[0]
        if not script.is_file():
            return [f"{args[0]} does not exist"]
        options = [a.split("=", 1)[0] for a in args[1:] if a.startswith("--")]
        helps = _script_helps() if options else {}
        return _unknown_options(args[0], options, helps.get(args[0], ""))
    if program in scripts:
        target = (
            (shutil.which(program),) if shutil.which(program) else _entry_point(scripts[program])
        )
    elif program == "pip" and args[:1] == ["install"]:
        extras = _pyproject()["project"].get("optional-dependencies", {})
        for arg in args[1:]:
            for group in re.findall(r"\[([\w,-]+)\]", arg):
                problems += [
                    f"pip extra [{e}] is not in pyproject.toml"
                    for e in group.split(",")
                    if e not in extras
                ]
    if target is not None and options:
        problems += _unknown_options(program, options, _help(target))
    return problems


def _unknown_options(program: str, options: list[str], help_text: str) -> list[str]:
    return [
        f"{program}: {o} is not in its --help"
        for o in options
        if not re.search(rf"(?<![\w-]){re.escape(o)}(?![\w-])", help_text)
    ]


def _bash_blocks() -> list[tuple[str, Block]]:
    return [
        (page, b)
        for page in PAGES
        for b in parse_blocks((ROOT / page).read_text(encoding="utf-8"))
        if b.lang in ("bash", "sh", "shell")
    ]


@pytest.mark.parametrize("page", sorted({p for p, _ in _bash_blocks()}))
def test_bash_blocks_are_sound(page):
    problems = []
    for _, block in [(p, b) for p, b in _bash_blocks() if p == page]:
        where = f"{page}, line {block.line} ({block.first_line!r})"
        syntax = subprocess.run(
            ["bash", "-n"], input=block.text, capture_output=True, text=True, check=False
        )
        if syntax.returncode != 0:
            problems.append(f"{where}: bash -n: {syntax.stderr.strip()}")
            continue
        for words in _commands(block.text):
            problems += [f"{where}: {p}" for p in _check_command(words)]
    assert not problems, "\n".join(problems)


def test_readme_setup_commands():
    """The README's two set-up commands: install with extras, run an example, pytest."""
    blocks = [
        b
        for b in parse_blocks((ROOT / "README.md").read_text(encoding="utf-8"))
        if b.lang == "bash"
    ]
    assert blocks, "README.md has no bash block"
    first = _commands(blocks[0].text)
    assert first[0][:2] == ["pip", "install"] and any("[" in w for w in first[0]), first
    assert any(c[0] == "pytest" for c in first), first


# The runner's own conventions, on small texts.
def test_output_convention():
    assert output_matches("mean 0.5000 rad\n[1 2 3]", "mean 0.50001 rad\n[1 2  3]\n")
    assert output_matches("took ... steps: 4", "took 12 (of 100) steps: 4")
    assert not output_matches("mean 0.5000 rad", "mean 0.51 rad")
    assert not output_matches("converged True", "converged False")
    assert not output_matches("a\nb", "a")
    assert output_matches("1e-09 ...", "1.4e-09 float32")
    assert not output_matches("steps 4", "steps 4.0")
    assert output_matches("17.17 dB", "17.1749 dB") and not output_matches("17.17 dB", "17.19 dB")


def test_block_parser():
    text = (
        "Intro.\n\n```python\nprint(1)\n```\n\n```output\n1\n```\n\n"
        "<!-- docs-test: skip needs two hosts -->\n```python\nx\n```\n\ntext\n\n```output\nno\n```\n"
    )
    blocks = parse_blocks(text)
    assert [b.lang for b in blocks] == ["python", "python", "output"]
    assert blocks[0].output is not None and blocks[0].output.text == "1\n"
    assert blocks[1].skip == "needs two hosts" and blocks[1].output is None
    assert _commands('pip install -e ".[a,b]" && python x.py --k 1 \\\n  --j 2  # c\npytest') == [
        ["pip", "install", "-e", ".[a,b]"],
        ["python", "x.py", "--k", "1", "--j", "2"],
        ["pytest"],
    ]
