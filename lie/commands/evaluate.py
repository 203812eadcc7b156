"""lietraj-evaluate: APE and RPE of a trajectory estimate against a reference.

    lietraj-evaluate groundtruth.txt estimate.txt    # APE and RPE, no alignment (as evo)
    lietraj-evaluate ref.txt est.txt --align --plot  # = evo_ape tum ref.txt est.txt --align --plot
    lietraj-evaluate gt.csv vio.txt --align 4dof --offset auto --rpe-delta 1 --rpe-unit m
    lietraj-evaluate gt.txt mono.txt -as --results results.json --plot figure.png  # Sim(3)

Reads TUM, EuRoC (.csv) or KITTI (12 numbers per line) files, matches the estimate's
timestamps to the reference's (within --max-dt seconds, after --offset seconds, or an
offset searched with the --align fit for --offset auto), aligns the estimate if asked
(none by default, as evo; se3, sim3, origin or 4dof, on the first --n-align matched poses
if given), prints the APE and
RPE statistics as markdown tables (evo's definitions: `lie.metrics.ape` / `rpe`; lengths
in --length-unit, angles in degrees), and optionally writes a figure (--plot) and the
numbers as JSON or CSV (--results, by the file's extension; metres and degrees).

For evo users: ``evo_ape tum ref.txt est.txt --align --plot`` is
``lietraj-evaluate ref.txt est.txt --align --plot`` (both print APE; this command also
prints the RPE, as ``evo_rpe`` would with ``--delta 1 --delta_unit f``). As in evo, nothing
is aligned unless asked: ``-a``/``--align`` alone is evo's ``-a``/``--align`` (se3),
``-as`` or ``-a -s`` (``--align sim3``) is ``--align --correct_scale``, ``-s`` alone
corrects the scale only (evo's ``-s``), ``--align origin`` is ``--align_origin``, ``-ap``
and ``-asp`` combine as in evo, ``-p``/``--plot PATH`` is ``--save_plot PATH``,
``--n-align`` is ``--n_to_align``, ``--max-dt`` is ``--t_max_diff``, ``--offset`` is
``--t_offset``, ``--length-unit m`` is ``--change_unit m``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import inspect
import json
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .. import metrics
from ..align import ALIGNMENTS, Sim3, estimate_offset
from ..io import Trajectory
from ..so3 import SO3
from .arguments import (
    FORMATS,
    LENGTH_UNITS,
    OneLineParser,
    finite_float,
    format_table,
    load_trajectory,
    non_negative_float,
    positive_float,
    positive_int,
    run,
    seconds_or_auto,
    use_compilation_cache,
)
from .figures import break_at_gaps, pyplot, rolling_median, save_figure

__all__ = [
    "STATISTICS",
    "Evaluation",
    "add_evaluation_options",
    "build_parser",
    "check_options",
    "describe",
    "evaluate",
    "main",
    "plot",
    "summary",
    "write_results",
]

#: The statistics printed and written, in evo's order.
STATISTICS = ("rmse", "mean", "median", "std", "min", "max", "sse")
_APE_DEFAULTS = inspect.signature(metrics.ape).parameters
_RPE_DEFAULTS = inspect.signature(metrics.rpe).parameters


def _default(name: str, fallback: Any) -> Any:
    p = _APE_DEFAULTS.get(name)
    return fallback if p is None or p.default is inspect.Parameter.empty else p.default


_PLOT = "evaluate.png"  # -p/--plot alone


class _AlignAction(argparse.Action):
    """``-a``/``--align [METHOD]``: alone se3 (evo's ``-a``); evo's combined flags ``-as``,
    ``-ap``, ``-asp`` are ``-a -s``, ``-a -p``, ``-a -s -p``."""

    def __call__(self, parser, namespace, values, option_string=None):
        value = self.const if values is None else values
        flags = set(value) if option_string == "-a" and value not in ALIGNMENTS else set()
        if flags and flags <= {"s", "p"} and ("p" not in flags or hasattr(namespace, "plot")):
            if "s" in flags:
                namespace.correct_scale = True
            if "p" in flags:
                namespace.plot = _PLOT
            value = self.const
        if value not in ALIGNMENTS:
            choices = ", ".join(map(repr, ALIGNMENTS))
            hint = "; -a alone goes after the files" if Path(value).exists() else ""
            raise argparse.ArgumentError(
                self, f"invalid choice: {value!r} (choose from {choices}){hint}"
            )
        setattr(namespace, self.dest, value)


def add_evaluation_options(p: argparse.ArgumentParser) -> None:
    """Adds the evaluation options (formats, association, offset, alignment, RPE pairs,
    relations, length unit) to a parser: what ``lietraj-evaluate`` and
    examples/evaluate.py share. Defaults are `lie.metrics.ape`'s where it has one (no
    alignment, as evo; a parser may `set_defaults(align=...)` after this call)."""
    p.add_argument("--format", choices=FORMATS, default="auto", help="both files' format")
    p.add_argument("--ref-times", default=None, help="times file of a KITTI reference")
    p.add_argument("--est-times", default=None, help="times file of a KITTI estimate")
    p.add_argument(
        "-a",
        "--align",
        nargs="?",
        const="se3",
        action=_AlignAction,
        metavar="{" + ",".join(ALIGNMENTS) + "}",
        default=_default("align", None) or "none",
        help="alignment of the estimate (alone: se3, as evo's -a/--align; none: as given)",
    )
    p.add_argument(
        "-s",
        "--correct-scale",
        action="store_true",
        help="with -a (se3): a Sim(3) alignment (evo's -as); without: the scale only (evo's -s)",
    )
    p.add_argument("--n-align", type=positive_int, default=None, help="align on the first n poses")
    p.add_argument(
        "--gravity", type=finite_float, nargs=3, default=(0.0, 0.0, 1.0), help="axis for 4dof"
    )
    p.add_argument(
        "--max-dt",
        type=non_negative_float,
        default=metrics.DEFAULT_MAX_DT,
        help="association tolerance [s]",
    )
    p.add_argument(
        "--offset",
        type=seconds_or_auto,
        default=0.0,
        help="seconds added to the estimate's times, or 'auto' (searched with the --align fit, "
        "se3 without one)",
    )
    p.add_argument(
        "--offset-window",
        type=positive_float,
        default=1.0,
        help="--offset auto searches [-w, w] seconds",
    )
    p.add_argument("--rpe-delta", type=positive_float, default=1.0, help="RPE pair distance")
    p.add_argument(
        "--rpe-unit", choices=metrics.DELTA_UNITS, default="frames", help="unit of --rpe-delta"
    )
    p.add_argument("--all-pairs", action="store_true", help="RPE: every pose starts a pair")
    p.add_argument(
        "--pair-selection",
        choices=metrics.PAIR_SELECTIONS,
        default=_RPE_DEFAULTS["pair_selection"].default,
        help="RPE --all-pairs partners (lie.metrics.rpe's pair_selection)",
    )
    p.add_argument(
        "--ape-relations",
        nargs="+",
        choices=metrics.RELATIONS,
        metavar="RELATION",
        default=["translation", "rotation_angle"],
        help=f"APE pose relations printed, of {', '.join(metrics.RELATIONS)}",
    )
    p.add_argument(
        "--rpe-relations",
        nargs="+",
        choices=metrics.RELATIONS,
        metavar="RELATION",
        default=["translation", "rotation_angle"],
        help=f"RPE pose relations printed, of {', '.join(metrics.RELATIONS)}",
    )
    p.add_argument(
        "--length-unit", choices=tuple(LENGTH_UNITS), default="cm", help="printed lengths"
    )


def check_options(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The checks that span options (one-line parser errors naming the option)."""
    if not any(args.gravity):
        p.error(f"argument --gravity: must be a non-zero vector, got {args.gravity}")
    if getattr(args, "correct_scale", False):
        if args.align == "se3":
            args.align = "sim3"  # evo's --align --correct_scale
        elif args.align not in ("sim3", "none"):
            p.error(
                f"argument -s/--correct-scale: a scale correction goes with se3/sim3 or no "
                f"alignment, not --align {args.align}"
            )
    if args.rpe_unit == "frames" and not float(args.rpe_delta).is_integer():
        p.error(
            f"argument --rpe-delta: must be an integer with --rpe-unit frames, "
            f"got {args.rpe_delta:g}"
        )


def build_parser(prog: str = "lietraj-evaluate") -> OneLineParser:
    """The ``lietraj-evaluate`` parser: the two files, `add_evaluation_options`, --plot,
    --results and --no-cache."""
    doc = __doc__ or ""
    p = OneLineParser(prog=prog, description=doc.split("\n\n", 1)[1], epilog=None)
    p.add_argument("reference", help="reference trajectory (TUM, EuRoC .csv or KITTI)")
    p.add_argument("estimate", help="estimated trajectory (TUM, EuRoC .csv or KITTI)")
    add_evaluation_options(p)
    p.add_argument(
        "-p",
        "--plot",
        nargs="?",
        const=_PLOT,
        default=None,
        help="write the figure to this PNG (alone: evaluate.png)",
    )
    p.add_argument("--results", default=None, help="write the numbers to a .json or .csv file")
    p.add_argument(
        "--no-cache", action="store_true", help="do not use JAX's persistent compilation cache"
    )
    return p


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One evaluation: the APE and RPE results by relation and how they were matched.

    Attributes:
        ape, rpe: `lie.metrics.MetricResult` by relation name (always with
            ``"translation"``, which the figure draws).
        offset: the time offset added to the estimate, seconds.
        offset_fit: the `lie.offset.TimeOffset` of ``--offset auto``, else None.
        estimate_rows: poses in the estimate file.
        options: the options used (align, n_align, max_dt, rpe_delta, rpe_unit, ...).
    """

    ape: dict[str, metrics.MetricResult]
    rpe: dict[str, metrics.MetricResult]
    offset: float
    offset_fit: Any
    estimate_rows: int
    options: dict[str, Any]


def evaluate(reference: Trajectory, estimate: Trajectory, args: argparse.Namespace) -> Evaluation:
    """APE and RPE of `estimate` against `reference` with the evaluation options of
    `add_evaluation_options` (`args`), computing the translation relation too.

    Raises:
        ValueError: what `lie.metrics.ape`/`rpe`/`estimate_offset` refuse (no matched
            poses, degenerate alignment, an offset at the edge of the search window:
            the message names --offset-window).
    """
    scale_only = args.align == "none" and getattr(args, "correct_scale", False)
    method = "sim3" if scale_only else args.align
    align = dict(align=method, n_align=args.n_align, gravity=tuple(args.gravity))
    fit = None
    if args.offset == "auto":
        # Without alignment the search fits se3, as `lie.metrics.ape` does (an unfitted
        # search would compare the frames, not the clocks); -s alone searches with sim3.
        search = dict(align, align="se3") if method == "none" else align
        try:
            fit = estimate_offset(
                reference, estimate, max_dt=args.max_dt, window=args.offset_window, **search
            )
        except ValueError as err:
            text = str(err).replace("`window`", "--offset-window")
            raise ValueError(f"--offset auto: {text}") from None
        offset = float(fit.offset)
    else:
        offset = float(args.offset)
    common = dict(max_dt=args.max_dt, offset=offset, **align)
    if scale_only:  # evo's -s without -a: the Sim(3) fit's scale about the origin, alone
        s = float(metrics.ape(reference, estimate, **common).alignment.scale)
        common["align"] = Sim3(SO3.identity(), jnp.zeros(3), s)
    ape = {}
    for r in dict.fromkeys(["translation", *args.ape_relations]):
        with _option("--ape-relations"):
            ape[r] = metrics.ape(reference, estimate, relation=r, **common)
    rpe_options = dict(all_pairs=args.all_pairs, pair_selection=args.pair_selection, **common)
    rpe = {}
    for r in dict.fromkeys(["translation", *args.rpe_relations]):
        with _option("--rpe-relations"):
            rpe[r] = metrics.rpe(
                reference, estimate, args.rpe_delta, args.rpe_unit, relation=r, **rpe_options
            )
    options = {k: v for k, v in vars(args).items() if k in _OPTION_NAMES}
    return Evaluation(ape, rpe, offset, fit, len(estimate), options)


@contextlib.contextmanager
def _option(name: str) -> Iterator[None]:
    """Names the option in a library refusal of its `relation`."""
    try:
        yield
    except ValueError as err:
        if "`relation`" in str(err):
            raise ValueError(f"{name}: {err}") from None
        raise


_OPTION_NAMES = (
    "align",
    "correct_scale",
    "n_align",
    "gravity",
    "max_dt",
    "offset_window",
    "rpe_delta",
    "rpe_unit",
    "all_pairs",
    "pair_selection",
    "ape_relations",
    "rpe_relations",
    "length_unit",
)


def _scaled(res: metrics.MetricResult, length_unit: str) -> tuple[float, str]:
    """(factor, unit label) for printing `res` in `length_unit`."""
    if res.unit == "m":
        return LENGTH_UNITS[length_unit], length_unit
    return 1.0, res.unit or "no unit"


def _method(options: dict[str, Any]) -> str:
    """The alignment done: the --align method, or "scale" for -s alone."""
    align = options.get("align", "none")
    return "scale" if align == "none" and options.get("correct_scale") else align


def _alignment_text(ev: Evaluation, length_unit: str) -> str:
    method = _method(ev.options)
    if method == "none":
        return "alignment none: the estimate as given (as evo without -a; -a aligns se3)"
    res = ev.ape["translation"]
    sim = res.alignment
    if method == "scale":
        return f"alignment scale only (evo's -s): scale {float(sim.scale):.6g}"
    w = np.asarray(sim.rotation.wxyz, np.float64)
    v = w[1:]
    angle = float(np.rad2deg(2 * np.arctan2(np.linalg.norm(v), abs(w[0]))))
    t = LENGTH_UNITS[length_unit] * np.asarray(sim.translation, np.float64)
    n = ev.options.get("n_align")
    on = f"on the first {n} matched poses" if n else "on all matched poses"
    return (
        f"alignment {method} ({on}): rotation {angle:.3f} deg, translation "
        f"({t[0]:.4g}, {t[1]:.4g}, {t[2]:.4g}) {length_unit}, scale {float(sim.scale):.6g}"
    )


def describe(ev: Evaluation) -> str:
    """The printed report: the matching, the alignment and the APE and RPE tables (every
    number with its unit: lengths in the evaluation's length unit, angles in degrees)."""
    unit = ev.options.get("length_unit", "m")
    k = LENGTH_UNITS[unit]
    lines = []
    if ev.offset_fit is not None:
        fit = ev.offset_fit
        lines.append(
            f"estimated time offset {1e3 * ev.offset:+.2f} ms ({fit.alignment} fit: "
            f"translation RMSE {k * float(fit.value):.4g} {unit} over {fit.matches} matched poses)"
        )
    a_t = ev.ape["translation"]
    lines.append(
        f"matched {a_t.errors.size} of {ev.estimate_rows} estimated poses within "
        f"{1e3 * ev.options['max_dt']:g} ms (offset {1e3 * ev.offset:+.2f} ms)"
    )
    lines.append(_alignment_text(ev, unit))
    header = ["relation", "n", *STATISTICS]

    def rows(results: dict[str, metrics.MetricResult], chosen: Sequence[str]) -> list[list]:
        out = []
        for r in chosen:
            res = results[r]
            f, label = _scaled(res, unit)
            stats = res.stats.as_dict()
            # sse is a sum of squares: its unit is the square of the relation's.
            values = [f * stats[s] if s != "sse" else f * f * stats[s] for s in STATISTICS]
            out.append([f"{r} [{label}]", res.errors.size, *values])
        return out

    lines.append(
        format_table(
            "APE (absolute pose error, E = P⁻¹Q; sse in squared units)",
            header,
            rows(ev.ape, ev.options["ape_relations"]),
        )
    )
    r_t = ev.rpe["translation"]
    mode = "consecutive"
    if ev.options.get("all_pairs"):
        mode = f"all, {ev.options.get('pair_selection')} selection,"
    lines.append(
        format_table(
            f"RPE (relative pose error over {r_t.delta:g} {r_t.delta_unit}, {mode} pairs: "
            f"{r_t.errors.size})",
            header,
            rows(ev.rpe, ev.options["rpe_relations"]),
        )
    )
    return "\n".join(lines)


def summary(ev: Evaluation) -> dict[str, Any]:
    """The evaluation as plain numbers (JSON-ready): lengths in metres, angles in degrees,
    each relation with its unit."""

    def block(results: dict[str, metrics.MetricResult]) -> dict[str, Any]:
        return {
            r: {"unit": res.unit, "n": int(res.errors.size), **res.stats.as_dict()}
            for r, res in results.items()
        }

    sim = ev.ape["translation"].alignment
    r_t = ev.rpe["translation"]
    return {
        "matches": int(ev.ape["translation"].errors.size),
        "estimate_rows": ev.estimate_rows,
        "offset_s": ev.offset,
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in ev.options.items()},
        "alignment": {
            "scale": float(sim.scale),
            "rotation_wxyz": np.asarray(sim.rotation.wxyz, np.float64).tolist(),
            "translation_m": np.asarray(sim.translation, np.float64).tolist(),
        },
        "ape": block(ev.ape),
        "rpe": {"delta": r_t.delta, "delta_unit": r_t.delta_unit, **block(ev.rpe)},
    }


def write_results(ev: Evaluation, path: str) -> str:
    """Writes `summary` as JSON (``.json``) or one row per metric and relation as CSV
    (``.csv``: metric, relation, unit, n and the statistics). Returns the path.

    Raises:
        ValueError: another extension.
    """
    out = Path(path)
    if out.suffix not in (".json", ".csv"):
        raise ValueError(f"--results must end in .json or .csv, got {path!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix == ".json":
        out.write_text(json.dumps(summary(ev), indent=2) + "\n", encoding="utf-8")
        return str(out)
    with open(out, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["metric", "relation", "unit", "n", *STATISTICS])
        for name, results in (("APE", ev.ape), ("RPE", ev.rpe)):
            for r, res in results.items():
                stats = res.stats.as_dict()
                values = (repr(stats[s]) for s in STATISTICS)
                w.writerow([name, r, res.unit, res.errors.size, *values])
    return str(out)


def plot(
    ev: Evaluation,
    reference: Trajectory,
    path: str,
    size: tuple[float, float] = (12.0, 8.4),
) -> str:
    """The four evo-style panels of `ev` (translation relation, in the length unit): the
    estimate seen from above coloured by its APE over the reference, the APE and RPE over
    time with rolling medians and the statistics, the error per axis, the APE histogram.
    Saved as a PNG at `path`; returns the path.

    Raises:
        ModuleNotFoundError: matplotlib is missing (`lie.commands.figures.pyplot`).
    """
    plt = pyplot()
    from matplotlib.collections import LineCollection

    unit = ev.options.get("length_unit", "m")
    k = LENGTH_UNITS[unit]
    a_t, r_t = ev.ape["translation"], ev.rpe["translation"]
    t0 = reference.timestamps[0]
    t = a_t.timestamps - t0
    err = k * a_t.errors
    p_ref = np.asarray(a_t.reference.translation, np.float64)
    p_est = np.asarray(a_t.estimate.translation, np.float64)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    max_gap = 5 * dt
    window = max(3, round(1.0 / dt) | 1)  # about one second of samples
    fig, ((ax_xy, ax_t), (ax_xyz, ax_h)) = plt.subplots(2, 2, figsize=size)
    ape_c, rpe_c = "tab:red", "tab:blue"

    full_ref = np.asarray(reference.poses.translation, np.float64)
    xy = break_at_gaps(reference.timestamps, full_ref[:, 0], full_ref[:, 1], max_gap=1.0)[1:]
    ax_xy.plot(*xy, "--", color="black", lw=0.8, label="reference", zorder=3)  # on top
    segments = np.stack([p_est[:-1, :2], p_est[1:, :2]], axis=1)
    keep = np.diff(t) <= max_gap
    lines = LineCollection(segments[keep], cmap="viridis", linewidths=1.6)
    lines.set_array(0.5 * (err[:-1] + err[1:])[keep])
    ax_xy.add_collection(lines)
    ax_xy.autoscale()
    fig.colorbar(lines, ax=ax_xy, label=f"APE translation [{unit}]")
    method = _method(ev.options)
    how = "not aligned" if method == "none" else f"{method}-aligned"
    title = f"Estimate seen from above ({how}, colour: APE)"
    ax_xy.set(xlabel="x [m]", ylabel="y [m]", title=title)
    ax_xy.axis("equal")
    ax_xy.legend(fontsize=8, loc="best")

    s = a_t.stats
    tt, raw, med = break_at_gaps(t, err, rolling_median(err, window), max_gap=max_gap)
    ax_t.plot(tt, raw, color=ape_c, lw=0.5, alpha=0.3, label="APE (each pose)")
    ax_t.plot(tt, med, color=ape_c, lw=1.6, label=f"APE, rolling median ({window} poses)")
    ax_t.axhline(k * s.rmse, color="black", lw=1, label=f"APE rmse {k * s.rmse:.3g} {unit}")
    ax_t.axhline(
        k * s.median, color="black", lw=1, ls="--", label=f"APE median {k * s.median:.3g} {unit}"
    )
    r_time, r_err = r_t.timestamps - t0, k * r_t.errors
    label = f"RPE over {r_t.delta:g} {r_t.delta_unit}"
    if r_err.size >= 50:
        spacing = float(np.median(np.diff(r_time)))
        rt, rm = break_at_gaps(r_time, rolling_median(r_err, window), max_gap=5 * spacing)
        ax_t.plot(rt, rm, color=rpe_c, lw=1, label=f"{label}, rolling median")
    else:
        ax_t.plot(r_time, r_err, "o", color=rpe_c, ms=3, label=f"{label}, each pair")
    ax_t.set(xlabel="time [s]", ylabel=f"translation error [{unit}]", title="Error over time")
    ax_t.set_ylim(bottom=0)
    ax_t.legend(fontsize=7, loc="upper right")

    d = k * (p_est - p_ref)
    axis_colours = ("tab:orange", "tab:green", "tab:purple")
    for i, (name, c) in enumerate(zip("xyz", axis_colours, strict=True)):
        tt, raw, med = break_at_gaps(t, d[:, i], rolling_median(d[:, i], window), max_gap=max_gap)
        ax_xyz.plot(tt, raw, color=c, lw=0.4, alpha=0.3)
        ax_xyz.plot(tt, med, color=c, lw=1.4, label=name)
    ax_xyz.axhline(0.0, color="black", lw=0.6)
    ax_xyz.set(
        xlabel="time [s]",
        ylabel=f"estimate − reference [{unit}]",
        title="Translation error per axis (faint: each pose; solid: rolling median)",
    )
    ax_xyz.legend(fontsize=8, ncol=3, loc="upper right")

    ax_h.hist(err, bins=min(80, max(10, err.size // 40)), color=ape_c, alpha=0.7)
    ax_h.axvline(k * s.rmse, color="black", lw=1.2, label="rmse")
    ax_h.axvline(k * s.median, color="black", lw=1.2, ls="--", label="median")
    ax_h.set(
        xlabel=f"APE translation [{unit}]",
        ylabel="poses",
        title=f"APE histogram ({err.size} poses)",
    )
    ax_h.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def _work(argv: Sequence[str] | None, out: Callable[[str], Any] = print) -> Evaluation:
    p = build_parser()
    args = p.parse_args(argv)
    check_options(p, args)
    use_compilation_cache(not args.no_cache)
    jax.config.update("jax_enable_x64", True)
    ref, _ = load_trajectory(args.reference, args.format, args.ref_times)
    out(f"reference: {ref.report}")
    est, _ = load_trajectory(args.estimate, args.format, args.est_times)
    out(f"estimate: {est.report}")
    ev = evaluate(ref, est, args)
    out(describe(ev))
    if args.plot is not None:
        out(f"\nfigure: {plot(ev, ref, args.plot)}")
    if args.results is not None:
        out(f"results: {write_results(ev, args.results)}")
    return ev


def main(argv: Sequence[str] | None = None) -> int:
    """The ``lietraj-evaluate`` command (see the module notes or ``--help``) on `argv` (None:
    ``sys.argv[1:]``); returns the exit status: 0, or 2 after a one-line error (bad options
    exit through `SystemExit` with status 2)."""
    return run(_work, argv, prog="lietraj-evaluate")


def __dir__() -> list[str]:
    """The public names (`__all__`)."""
    return list(__all__)


if __name__ == "__main__":
    sys.exit(main())
