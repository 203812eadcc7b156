"""The video example's figures: calibration, alignment PSNR, stabilisation, wall time.

Run:  python examples/benchmarks/video_example.py           (the shared frames 99–150)
      python examples/benchmarks/video_example.py --quick   (the embedded excerpt, --quick)

Runs ``examples/stabilise_video.py`` in fresh processes without compilation cache: three
cold runs for the wall time (the median), then one more with ``--sweep --split-half`` for
the sensitivity rows. Every figure is read from the example's ``metrics.json``, which
computes them from the written PNG files with the data README's PSNR and jitter
functions. The shared frames are ``../shared/data/phone_gyro`` next to the checkout; the
embedded excerpt (frames 99–110) stands in when they are absent.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import print_rows, row

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "data" / "phone_gyro"
EXAMPLE = ROOT / "examples" / "stabilise_video.py"
TABLE = "video_example"


def _arguments(quick: bool) -> tuple[list[str], str]:
    if quick or not (SHARED / "gyro.txt").exists():
        extra = ["--quick"] if quick else []
        return extra, "embedded excerpt, frames 99–110" + (" (--quick)" if quick else "")
    data = [
        "--frames", str(SHARED / "frames"), "--gyro", str(SHARED / "gyro.txt"),
        "--frame-times", str(SHARED / "framestamp.txt"), "--first", "99", "--last", "150",
    ]  # fmt: skip
    return data, "shared frames 99–150"


def _run(arguments: list[str], out: Path) -> tuple[float, dict]:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, str(EXAMPLE), *arguments, "--out", str(out), "--no-cache"],
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    wall = time.perf_counter() - t0
    return wall, json.loads((out / "metrics.json").read_text())


def _value(table_row: dict, value: str, target: str = "") -> dict:
    table_row["extra"] = {"value": value, "target": target}
    return table_row


def rows(quick: bool) -> list[dict]:
    """The rows of the video example table (see the module docstring)."""
    arguments, what = _arguments(quick)
    with tempfile.TemporaryDirectory() as tmp:
        walls = []
        for k in range(1 if quick else 3):
            wall, m = _run(arguments, Path(tmp) / f"run{k}")
            walls.append(wall)
        _, s = _run([*arguments, "--sweep", "--split-half"], Path(tmp) / "sweep")
    cal = m["calibration"]
    pairs = [p for p in m["pairs"] if 100 <= p["k"] <= 149] or m["pairs"]
    span = f"pairs {pairs[0]['k']}…{pairs[-1]['k']}"
    before = statistics.mean(p["psnr_before_db"] for p in pairs)
    after = statistics.mean(p["psnr_after_db"] for p in pairs)
    ms = 1e3
    out = [
        _value(
            row(TABLE, "aligned mean PSNR (no warp → calibrated gyro)", f"{what}; {span}", None),
            f"{before:.2f} → {after:.2f} dB",
            "≥ 17.12 dB (the source's hand-set banded method: 17.17 dB)"
            if what.startswith("shared")
            else "",
        ),
        _value(
            row(TABLE, "time offset (frame clock → gyro clock)", what, None),
            f"{cal['time_offset_s'] * ms:.2f} ± {cal['time_offset_sigma_s'] * ms:.2f} ms",
        ),
        _value(
            row(TABLE, "readout (top row → bottom row)", what, None),
            f"{cal['readout_s'] * ms:.2f} ± {cal['readout_sigma_s'] * ms:.2f} ms"
            + (" (at the frame-period bound)" if cal["readout_at_bound"] else ""),
            f"≤ {cal['readout_max_s'] * ms:.2f} ms (the median frame period + 1 %)",
        ),
        _value(
            row(TABLE, "gyro_to_camera vs the source's hand-set axes", what, None),
            f"{m['known_gyro_to_camera_angle_deg']:.2f}°",
        ),
        _value(
            row(TABLE, "gyro bias", what, None),
            "("
            + ", ".join(f"{b:.4f}" for b in cal["gyro_bias"])
            + ") ± ("
            + ", ".join(f"{b:.4f}" for b in cal["gyro_bias_sigma"])
            + ") rad/s",
        ),
        _value(
            row(TABLE, "stabilised jitter (input → output)", what, None),
            f"{m['jitter_in_px']:.2f} → {m['jitter_out_px']:.2f} px/frame² "
            f"({m['jitter_out_px'] / m['jitter_in_px']:.2f}×)",
            "≤ 0.3×",
        ),
        _value(
            row(TABLE, "stabilised zoom; most black pixels in a frame", what, None),
            f"{m['zoom']:.3f}; {m['black_fraction_max'] * 100:.3f} % (input frames: "
            f"{m['input_black_fraction_max'] * 100:.3f} %)",
            "zoom ≤ 1.2; ≤ 1 %",
        ),
        _value(
            row(TABLE, "whole example, cold (median of runs)", what, statistics.median(walls)),
            f"{len(walls)} runs: " + ", ".join(f"{w:.1f} s" for w in walls),
            "≤ 60 s",
        ),
    ]
    sweep = s.get("sweep", {})
    if sweep:
        base = next(
            r for r in sweep["rows"] if r["offset_delta_s"] == 0 and r["readout_factor"] == 1
        )
        parts = []
        for r in sweep["rows"]:
            if r is base:
                continue
            label = (
                f"offset {r['offset_delta_s'] * ms:+.0f} ms"
                if r["readout_factor"] == 1
                else f"readout ×{r['readout_factor']:g}" + (" (bound)" if r.get("at_bound") else "")
            )
            parts.append(f"{label}: {r['mean_psnr_db'] - base['mean_psnr_db']:+.2f}")
        n = len(sweep["pairs"])
        out.append(
            _value(
                row(
                    TABLE, "PSNR change around the estimate (dB)", f"{n} pairs (every third)", None
                ),
                f"estimate {base['mean_psnr_db']:.2f} dB; " + "; ".join(parts),
            )
        )
    half = s.get("split_half")
    if half:
        out.append(
            _value(
                row(
                    TABLE,
                    "split half: calibrated on the first half, scored on the second",
                    f"frames {half['calibrated_on'][0]}–{half['calibrated_on'][1]} → pairs "
                    f"{half['scored_pairs'][0]}…{half['scored_pairs'][1]}",
                    None,
                ),
                f"{half['mean_psnr_before_db']:.2f} → {half['mean_psnr_db']:.2f} dB "
                f"(full calibration: {half['mean_psnr_full_calibration_db']:.2f} dB)",
            )
        )
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="one --quick run on the excerpt")
    print_rows(rows(p.parse_args(argv).quick))


if __name__ == "__main__":
    main()
