"""Helpers shared by the benchmark scripts: timing, rows and a plain markdown printer.

A benchmark function returns *rows*: dicts with

- ``table``: which table of BENCHMARKS.md the row belongs to;
- ``op`` and ``size``: what was measured (strings);
- ``time``: lietraj's time in seconds (warm: see `WARM`, every call
  blocked on with `jax.block_until_ready`);
- ``peers``: {library: seconds or None} measured in the same process, right after;
- ``extra``: {column: text} for columns of that table only (optional).
"""

from __future__ import annotations

import os
import statistics
import time

#: What a warm time is, in the tables' words.
WARM = (
    "the median of at least 5 samples after a warm-up call, each sample the mean of enough "
    "back-to-back calls to take 2 ms (one call when it takes longer)"
)
SAMPLE = 2e-3


def _median_of_samples(call, repeats: int) -> float:
    call()  # warm-up (compiles a jitted function)
    t0 = time.perf_counter()
    call()
    first = time.perf_counter() - t0
    number = max(1, int(SAMPLE / max(first, 1e-7)))
    times = [first] if number == 1 else []  # a long call is a sample of its own
    while len(times) < max(5, repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            call()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


def median_time(fn, *args, repeats: int = 5) -> float:
    """Warm time (s) of ``fn(*args)`` (see WARM); every call is blocked on
    (`jax.block_until_ready`)."""
    import jax

    return _median_of_samples(lambda: jax.block_until_ready(fn(*args)), repeats)


def host_time(fn, *args, repeats: int = 5) -> float:
    """Warm time (s) of a host (numpy/scipy) call, the same way."""
    return _median_of_samples(lambda: fn(*args), repeats)


def row(table, op, size, seconds, peers=None, **extra) -> dict:
    return {
        "table": table,
        "op": op,
        "size": str(size),
        "time": None if seconds is None else float(seconds),
        "peers": {k: (None if v is None else float(v)) for k, v in (peers or {}).items()},
        "extra": {k: str(v) for k, v in extra.items()},
    }


def load() -> str:
    return "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def fmt_time(s) -> str:
    """Seconds as µs, ms or s with three significant digits; "—" for none."""
    if s is None or s != s:
        return "—"
    if s < 1e-3:
        return f"{s * 1e6:.3g} µs"
    if s < 1.0:
        return f"{s * 1e3:.3g} ms"
    return f"{s:.3g} s"


def fmt_ratio(a, b) -> str:
    if a is None or b is None or a != a or b != b or b == 0:
        return "—"
    r = a / b
    return f"{r:.2f}" if r >= 0.1 else f"{r:.2g}"


def sci(n: int) -> str:
    """10⁶-style sizes (exact powers of ten), else the integer."""
    sup = str.maketrans("0123456789", "⁰¹²³⁴⁵⁶⁷⁸⁹")
    k = len(str(n)) - 1
    return f"10{str(k).translate(sup)}" if n == 10**k and k >= 2 else str(n)


def markdown(rows, peers=None, label="lietraj") -> list[str]:
    """One markdown table of rows (lietraj's time, each peer's time and lietraj / peer)."""
    if not rows:
        return []
    if peers is None:
        peers = list(dict.fromkeys(p for r in rows for p in r["peers"]))
    extras = list(dict.fromkeys(k for r in rows for k in r["extra"]))
    timed = any(r["time"] is not None for r in rows)
    head = ["operation", "size"] + ([label] if timed else [])
    for p in peers:
        head += [p, f"lietraj / {p}"]
    head += extras
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["op"], r["size"]] + ([fmt_time(r["time"])] if timed else [])
        for p in peers:
            t = r["peers"].get(p)
            cells += [fmt_time(t), fmt_ratio(r["time"], t)]
        cells += [r["extra"].get(k, "") for k in extras]
        out.append("| " + " | ".join(cells) + " |")
    return out


def print_rows(rows) -> None:
    """What the scripts' command lines print: one markdown table per ``table``."""
    for name in dict.fromkeys(r["table"] for r in rows):
        print(f"\n{name}\n")
        print("\n".join(markdown([r for r in rows if r["table"] == name])))
    print(f"\nload average: {load()}")
