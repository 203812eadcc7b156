"""What the command-line tools share: one-line errors, option types, loading, tables.

`OneLineParser` is an `argparse.ArgumentParser` whose errors are one line on stderr with
exit status 2 and whose ``--help`` shows every default; `run` turns the `ValueError` /
`OSError` a command's work raises (a missing file, input the library refuses) into the
same one line. The option types (`finite_float`, `positive_int`, …) refuse NaN and
infinities. `load_trajectory` reads TUM, EuRoC csv or KITTI files by name or by content.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax

from ..io import Trajectory, load_euroc, load_kitti, load_tum

__all__ = [
    "FORMATS",
    "LENGTH_UNITS",
    "HelpFormatter",
    "OneLineParser",
    "cache_dir",
    "finite_float",
    "format_table",
    "guess_format",
    "load_trajectory",
    "non_negative_float",
    "positive_float",
    "positive_int",
    "run",
    "seconds_or_auto",
    "use_compilation_cache",
]

#: The trajectory file formats of `load_trajectory` ("auto": by name and content).
FORMATS = ("auto", "tum", "euroc", "kitti")
#: Printed length units and their factor from metres.
LENGTH_UNITS = {"m": 1.0, "cm": 100.0}


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """``--help`` with every option's default and the description's own line breaks."""


class OneLineParser(argparse.ArgumentParser):
    """An `argparse.ArgumentParser` whose errors are one line on stderr (exit status 2):
    ``lietraj-evaluate: error: argument --offset: must be seconds or 'auto', got 'abc'``.
    Its ``--help`` shows the defaults (`HelpFormatter`) unless another formatter is given.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        """Exits with status 2 after one line: the message and a pointer to --help."""
        text = " ".join(message.split())
        self.exit(2, f"{self.prog}: error: {text} (--help lists the options)\n")


def run(
    main: Callable[[Any], Any], argv: Sequence[str] | None = None, prog: str | None = None
) -> int:
    """Runs ``main(argv)`` as a command: a `ValueError` or `OSError` (a missing or
    unreadable file, input the library refuses such as degenerate positions for an
    alignment) or a missing optional package (matplotlib for a figure) ends in one line
    on stderr and exit status 2 instead of a traceback.

    Arguments:
        main: the command's work, called with `argv`.
        argv: the arguments (None: ``sys.argv[1:]``, as argparse reads them).
        prog: the name in the message (default: the running program's file name).

    Returns:
        The exit status: 0 on success, 2 on a refused input. `SystemExit` from the parser
        (bad options, ``--help``) passes through.
    """
    try:
        main(argv)
    except (ValueError, OSError, ModuleNotFoundError) as err:
        name = prog or os.path.basename(sys.argv[0]) or "lietraj"
        text = " ".join(str(err).split())
        print(f"{name}: error: {text}", file=sys.stderr)
        return 2
    return 0


def _number(text: str, what: str, ok: Callable[[float], bool]) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def finite_float(text: str) -> float:
    """An argparse type: a finite number (the option's text → float)."""
    return _number(text, "a finite number", lambda v: True)


def non_negative_float(text: str) -> float:
    """An argparse type: a finite number ≥ 0."""
    return _number(text, "a finite number ≥ 0", lambda v: v >= 0)


def positive_float(text: str) -> float:
    """An argparse type: a finite number > 0."""
    return _number(text, "a finite number > 0", lambda v: v > 0)


def positive_int(text: str) -> int:
    """An argparse type: an integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer ≥ 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer ≥ 1, got {text!r}")
    return value


def seconds_or_auto(text: str) -> float | str:
    """An argparse type: a finite number of seconds, or ``"auto"``."""
    if text == "auto":
        return text
    try:
        return finite_float(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be seconds or 'auto', got {text!r}") from None


def guess_format(path: str | os.PathLike) -> str:
    """The format of a trajectory file: ``"euroc"`` for a ``.csv`` name, ``"kitti"`` when
    the first data line has 12 numbers, else ``"tum"``. A missing file reads as ``"tum"``
    (the loader then names it)."""
    if str(path).endswith(".csv"):
        return "euroc"
    try:
        with open(path, "rb") as f:
            for raw in f:
                text = raw.decode("utf-8", errors="replace").strip()
                if text and not text.startswith("#"):
                    return "kitti" if len(text.split()) == 12 else "tum"
    except OSError:
        pass
    return "tum"


def load_trajectory(
    path: str | os.PathLike, fmt: str = "auto", times: str | None = None
) -> tuple[Trajectory, str]:
    """Loads a trajectory file (`lie.io`'s loaders) and says which format it read.

    Arguments:
        path: the file.
        fmt: one of `FORMATS` (``"auto"``: `guess_format`).
        times: a KITTI times file (one time in seconds per line); KITTI only.

    Returns:
        (the `Trajectory`, the format read: ``"tum"``, ``"euroc"`` or ``"kitti"``).

    Raises:
        ValueError: an unknown format, `times` for another format, or the loaders' errors
            (`lie.io.TrajectoryFileError` names the file and line). OSError: an unreadable
            file.
    """
    if fmt not in FORMATS:
        raise ValueError(f"`fmt` must be one of {FORMATS}, got {fmt!r}")
    if fmt == "auto":
        fmt = guess_format(path)
    if times is not None and fmt != "kitti":
        raise ValueError(f"a times file is for KITTI poses; {os.fspath(path)} reads as {fmt}")
    if fmt == "euroc":
        return load_euroc(path), fmt
    if fmt == "kitti":
        return load_kitti(path, timestamps=times), fmt
    return load_tum(path), fmt


def cache_dir() -> Path:
    """Where the commands and examples keep JAX's persistent compilation cache:
    ``$XDG_CACHE_HOME/lietraj/jax`` (default ``~/.cache/lietraj/jax``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "lietraj" / "jax"


def use_compilation_cache(enabled: bool = True) -> str | None:
    """Switches JAX's persistent compilation cache on (unless `enabled` is False or the
    environment sets ``LIETRAJ_COMPILATION_CACHE=0``, as the test suite does).

    Every compiled program is stored, so a second run skips compilation. Returns the
    folder, or None when off.
    """
    if not enabled or os.environ.get("LIETRAJ_COMPILATION_CACHE", "1") == "0":
        return None
    path = cache_dir()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return str(path)


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.3e}"
    return str(v)


def format_table(title: str, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A markdown table under a title line (floats to 4 significant digits).

    Arguments:
        title: the line above the table.
        header: the column names (K,), with their units.
        rows: rows of K cells each (str, int or float).

    Returns:
        The text, starting with a blank line.
    """
    cells = [[_cell(v) for v in r] for r in rows]
    widths = [max(len(str(h)), *(len(r[i]) for r in cells)) for i, h in enumerate(header)]
    lines = ["", title]
    head = (str(h).ljust(w) for h, w in zip(header, widths, strict=True))
    lines.append("| " + " | ".join(head) + " |")
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    for r in cells:
        lines.append("| " + " | ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) + " |")
    return "\n".join(lines)


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
