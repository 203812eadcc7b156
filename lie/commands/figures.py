"""Figure helpers of the commands and examples: matplotlib (optional), rolling medians and
lines that break at gaps.

matplotlib is not a runtime dependency: `pyplot` imports it when a figure is drawn and
says how to install it when it is missing.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["break_at_gaps", "pyplot", "rolling_median", "save_figure"]


def pyplot() -> Any:
    """matplotlib's pyplot with the non-interactive Agg backend.

    Raises:
        ModuleNotFoundError: matplotlib is not installed (the message names the extra:
            ``pip install lietraj[examples]``).
    """
    os.environ.setdefault("MPLBACKEND", "Agg")
    try:
        import matplotlib
    except ModuleNotFoundError:
        raise ModuleNotFoundError(
            "figures need matplotlib: pip install 'lietraj[examples]' (or pip install matplotlib)"
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | os.PathLike, dpi: int = 110) -> str:
    """Saves `fig` at `path` (creating its folder), closes it and returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    pyplot().close(fig)
    return str(out)


def rolling_median(y: Any, window: int) -> np.ndarray:
    """The median of each centred window of `window` samples (shrunk at the ends).

    Arguments:
        y: values, shape (N,).
        window: samples per window (an even number counts as the next odd one).

    Returns:
        float64, shape (N,).
    """
    y = np.asarray(y, np.float64)
    half = max(int(window) // 2, 0)
    if half == 0 or y.size == 0:
        return y.copy()
    padded = np.pad(y, half, mode="constant", constant_values=np.nan)
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return np.nanmedian(windows, axis=-1)


def break_at_gaps(t: Any, *ys: Any, max_gap: float) -> tuple[np.ndarray, ...]:
    """(t, *ys) with a NaN row inserted after every step longer than `max_gap`, so that a
    line plot does not draw a straight segment across a gap.

    Arguments:
        t: times, shape (N,).
        ys: values, each of shape (N,) or (N, ...).
        max_gap: the longest step drawn as a line, in the unit of `t`.

    Returns:
        float64 arrays, each with one row more per gap.
    """
    t = np.asarray(t, np.float64)
    cut = np.flatnonzero(np.diff(t) > max_gap) + 1
    out_t = np.insert(t, cut, np.nan)
    return (out_t, *(np.insert(np.asarray(y, np.float64), cut, np.nan, axis=0) for y in ys))


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)
