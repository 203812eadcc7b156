"""The clock-offset search (issue "No silent failures, second pass", class 2): it fits the
alignment the caller asked for (sim3 on a scaled monocular estimate), never answers
outside its window (an optimum at the edge raises, naming `window`), and refuses grids it
cannot search (step > window)."""

from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lie import SE3, SO3
from lie.align import Sim3, estimate_offset
from lie.io import Trajectory, load_tum
from lie.metrics import ape, rpe

EMBEDDED = Path(__file__).resolve().parents[1] / "examples" / "data"

TRUE = 0.137  # seconds the estimate's clock is behind


def _poses(rotvec, p):
    q = Rotation.from_rotvec(rotvec).as_quat()[:, [3, 0, 1, 2]]
    return SE3(SO3(wxyz=jnp.asarray(q)), jnp.asarray(p))


def _motion(t):
    p = np.stack([1.5 * np.sin(0.8 * t), 1.2 * np.cos(0.5 * t), 0.3 * np.sin(1.3 * t + 0.4)], -1)
    rv = np.stack([0.3 * np.sin(0.7 * t), 0.2 * np.cos(0.9 * t), 0.8 * np.sin(0.3 * t)], -1)
    return rv, p


@pytest.fixture(scope="module")
def reference():
    t = np.arange(0.0, 12.0, 0.01)
    return Trajectory(t + 1000.0, _poses(*_motion(t)))


def _estimate(reference, shift, frame_rotvec, scale, noise=0.001, seed=0):
    """Every third reference time, seen `shift` s late by the estimate's clock, in a frame
    (rotation, translation) with a scale; positions with `noise` m per axis."""
    t = reference.timestamps[::3] - 1000.0
    rv, p = _motion(t)
    frame = Rotation.from_rotvec(frame_rotvec)
    rot = (frame * Rotation.from_rotvec(rv)).as_rotvec()
    pos = scale * frame.apply(p) + np.array([0.5, -2.0, 0.3])
    pos += noise * np.random.default_rng(seed).normal(size=pos.shape)
    return Trajectory(t + 1000.0 - shift, _poses(rot, pos))


def test_sim3_search_on_a_scaled_monocular_estimate(reference):
    # Scale 0.02, 1 mm of noise in the reference's metres. An SE(3) search found 110.8 ms.
    est = _estimate(reference, TRUE, [0.1, -0.3, 1.2], scale=0.02, noise=2e-5)
    found = estimate_offset(reference, est, align="sim3")
    assert found.alignment == "sim3" and abs(found.offset - TRUE) < 1e-3, found.offset
    assert estimate_offset(reference, est, with_scale=True).offset == found.offset
    # ape/rpe(offset="auto") search with their own alignment: the right offset, and the
    # APE of the noise (1 mm per axis: 1.7 mm).
    res = ape(reference, est, align="sim3", offset="auto")
    assert abs(res.offset - TRUE) < 1e-3, res.offset
    assert res.stats.rmse < 0.003 and float(res.alignment.scale) == pytest.approx(50, 1e-2)
    assert rpe(reference, est, align="sim3", offset="auto").offset == res.offset


def test_other_alignments_in_the_search(reference):
    yawed = _estimate(reference, 0.2, [0.0, 0.0, 0.9], scale=1.0)
    for method in ("se3", "4dof", "origin"):
        found = estimate_offset(reference, yawed, align=method)
        assert found.alignment == method and abs(found.offset - 0.2) < 1e-3, (method, found)
    # A tilted frame: a yaw cannot undo it, so the 4-DoF fit is worse than the SE(3) one.
    tilted = _estimate(reference, 0.2, [0.3, 0.0, 0.9], scale=1.0)
    assert estimate_offset(reference, tilted, align="4dof").value > 10 * (
        estimate_offset(reference, tilted, align="se3").value
    )
    # "none", and a given Sim3 (applied first): the estimate is then in the reference frame.
    frame = Sim3(SO3.exp(jnp.array([0.0, 0.0, 0.9])), jnp.array([0.5, -2.0, 0.3]))
    given = estimate_offset(reference, yawed, align=frame.inverse())
    assert given.alignment == "none" and abs(given.offset - 0.2) < 1e-3
    same_frame = frame.inverse().apply_to(yawed)
    assert abs(estimate_offset(reference, same_frame, align="none").offset - 0.2) < 1e-3


def test_never_outside_the_window(reference):
    # The case: the embedded sequence every third row, its clock 5 s off, searched
    # over ±1 s. The best grid point is the edge: refused, not −1.017 s.
    tum = load_tum(EMBEDDED / "freiburg1_xyz-groundtruth.txt")
    for shift in (5.0, -5.0):
        far = Trajectory(tum.timestamps[::3] - shift, tum.poses[::3])
        for criterion in ("ape", "matches"):
            with pytest.raises(ValueError, match=r"edge of the search window.*wider `window`"):
                estimate_offset(tum, far, window=1.0, criterion=criterion)
    est = _estimate(reference, 0.0, [0.1, -0.3, 1.2], scale=1.0)
    # A step wider than the window cannot be searched (it gave 0.3 s for window 0.1 s).
    with pytest.raises(ValueError, match="`step` must be at most `window`"):
        estimate_offset(reference, est, window=0.1, step=1.0)
    # Close to the edge but inside: found, and inside.
    near = Trajectory(est.timestamps - 0.97, est.poses)
    found = estimate_offset(reference, near, window=1.0)
    assert abs(found.offset - 0.97) < 1e-3 and -1.0 <= found.offset <= 1.0
    assert found.offsets[0] == -1.0 and found.offsets[-1] == 1.0
    # A window that is not a multiple of the step: its ends are searched too.
    inner = Trajectory(est.timestamps - 0.8, est.poses)
    odd = estimate_offset(reference, inner, window=1.0, step=0.3)
    assert odd.offsets[0] == -1.0 and odd.offsets[-1] == 1.0 and abs(odd.offset - 0.8) < 1e-3


def test_bad_search_options(reference):
    est = _estimate(reference, 0.0, [0.1, -0.3, 1.2], scale=1.0)
    with pytest.raises(ValueError, match="`align` must be None, one of"):
        estimate_offset(reference, est, align="se2")
    # None is `ape`'s default (no alignment), the same as "none".
    assert estimate_offset(reference, est, align=None).alignment == "none"
    with pytest.raises(ValueError, match="`with_scale=True`"):
        estimate_offset(reference, est, align="4dof", with_scale=True)
    with pytest.raises(ValueError, match="`n_align`"):
        estimate_offset(reference, est, n_align=0)
    with pytest.raises(ValueError, match="`gravity`"):
        estimate_offset(reference, est, align="4dof", gravity=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="`window`"):
        estimate_offset(reference, est, window=0.0)
