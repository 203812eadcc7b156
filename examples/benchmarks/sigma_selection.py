"""How good is the σ that `smoothing.select_sigma` chooses? Against the best fixed σ.

Run:  python examples/benchmarks/sigma_selection.py            (embedded data + noise)
      python examples/benchmarks/sigma_selection.py --ref GT.txt --est EST.txt

For every candidate σ of `select_sigma` (seconds; 0 = no smoothing) the poses are smoothed
with the time-aware Gaussian window (`smooth(..., times=, sigma=)`, quaternion mean) and
compared with the reference (rotation and translation RMSE after the same association and
SE(3) alignment as examples/smooth_trajectory.py). The table marks the σ chosen without the
reference (cross validation) and the best fixed σ for each error (which needs the
reference). The criterion of the evaluation issue: on noisy data the chosen σ's error is
within 10 % of the best fixed σ's; on a drift-dominated estimate it is not worse than no
smoothing by more than 1 %.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from _common import EMBEDDED, add_noise, print_table, rmse

import smoothing
from lie.align import align_umeyama, associate
from lie.io import load_tum


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ref", default=str(EMBEDDED))
    p.add_argument("--est", default=None, help="an estimate (default: the reference + noise)")
    p.add_argument("--rot-sigma-deg", type=float, default=1.0)
    p.add_argument("--trans-sigma-cm", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    ref = load_tum(args.ref)
    if args.est is None:
        t, truth = ref.timestamps, ref.poses
        noisy = add_noise(
            truth, args.seed, np.deg2rad(args.rot_sigma_deg), args.trans_sigma_cm / 100
        )
        pick = np.arange(len(t))
        what = f"{args.ref} + noise {args.rot_sigma_deg}°, {args.trans_sigma_cm} cm per axis"
    else:
        est = load_tum(args.est)
        iq, ir = associate(est.timestamps, ref.timestamps, max_dt=0.02)
        align, _ = align_umeyama(est.poses.translation[iq], ref.poses.translation[ir])
        t, noisy, truth, pick = est.timestamps, align @ est.poses, ref.poses[jnp.asarray(ir)], iq
        what = f"{args.est} against {args.ref} ({iq.size} poses associated)"
    sel = smoothing.select_sigma(noisy, t)
    pj = jnp.asarray(pick)
    rows, errs = [], []
    for s in np.asarray(sel.candidates):
        out = smoothing.smooth(noisy, times=t, sigma=jnp.asarray(s))
        r, tr, _ = rmse(out[pj], truth)
        errs.append((r, tr))
    errs = np.asarray(errs)
    chosen = smoothing.smooth(noisy, times=t, sigma=jnp.asarray(sel.sigma))
    r_c, t_c, _ = rmse(chosen[pj], truth)
    best_r, best_t = errs[:, 0].argmin(), errs[:, 1].argmin()
    for k, s in enumerate(np.asarray(sel.candidates)):
        mark_r = (" (best)" if k == best_r else "") + (
            " *" if np.isclose(s, sel.sigma_rotation) else ""
        )
        mark_t = (" (best)" if k == best_t else "") + (
            " *" if np.isclose(s, sel.sigma_translation) else ""
        )
        rows.append([f"{s:.4g}", f"{errs[k, 0]:.4g}{mark_r}", f"{errs[k, 1]:.4g}{mark_t}"])
    print(what)
    print_table(
        "RMSE against the reference for each fixed σ (* chosen by select_sigma)",
        ["σ [s]", "rotation [deg]", "translation [cm]"],
        rows,
    )
    none_r, none_t = errs[0]
    summary = [
        ["no smoothing (σ = 0)", none_r, none_t],
        ["best fixed σ (needs the reference)", errs[best_r, 0], errs[best_t, 1]],
        ["chosen by select_sigma", r_c, t_c],
        ["chosen / best", r_c / errs[best_r, 0], t_c / errs[best_t, 1]],
        ["chosen / no smoothing", r_c / none_r, t_c / none_t],
    ]
    print_table("Summary", ["", "rotation", "translation"], summary)
    return {
        "chosen": (r_c, t_c),
        "best": (errs[best_r, 0], errs[best_t, 1]),
        "none": (none_r, none_t),
    }


SLAM = Path(__file__).resolve().parents[3] / "shared" / "data"


def rows(quick: bool = False) -> list[dict]:
    """The chosen σ's errors on the embedded data (and on the fr2/desk ORB-SLAM estimate
    where ../shared/data has it), against no smoothing and the best fixed σ."""
    import contextlib
    import io

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _timing import row

    cases = [("embedded fr1/xyz + 1°, 1 cm noise", [])]
    ref, est = SLAM / "fr2_desk_groundtruth.txt", SLAM / "fr2_desk_ORB.txt"
    if ref.exists() and est.exists() and not quick:
        cases.append(("fr2/desk ORB-SLAM (SE(3)-aligned)", ["--ref", str(ref), "--est", str(est)]))
    out = []
    for name, argv in cases:
        with contextlib.redirect_stdout(io.StringIO()):
            r = main(argv)
        cells = {}
        for k, what in enumerate(("rotation [deg]", "translation [cm]")):
            cells[f"{what}: none → chosen (best fixed σ)"] = (
                f"{r['none'][k]:.4g} → {r['chosen'][k]:.4g} ({r['best'][k]:.4g})"
            )
        out.append(row("accuracy", "select_sigma + smooth(times=, sigma=)", name, None, **cells))
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
