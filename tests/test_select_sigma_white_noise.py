"""select_sigma separates the signal from white (uncorrelated) noise only: the same noise
level, correlated over many samples (AR(1), like hand tremor), is kept as signal."""

import jax.numpy as jnp
import numpy as np

import lie
import smoothing

T = 400  # 4 s at 100 Hz


def _rms_deg(a, b):
    return float(np.rad2deg(np.sqrt(np.mean(np.asarray(lie.geodesic_distance(a, b)) ** 2))))


def test_white_noise_is_removed_coloured_noise_is_kept():
    t = np.arange(T) / 100.0
    truth = lie.SO3.exp(
        jnp.asarray(np.stack([0.5 * np.sin(0.7 * t), 0.3 * np.cos(0.4 * t), 0.2 * t], -1))
    )
    rng = np.random.default_rng(0)
    sigma = np.deg2rad(1.0)  # per axis, both kinds
    white = rng.normal(size=(T, 3)) * sigma
    rho = 0.95  # correlation time 20 samples (0.2 s)
    innovations = rng.normal(size=(T, 3)) * sigma * np.sqrt(1.0 - rho**2)
    coloured = np.zeros((T, 3))
    coloured[0] = rng.normal(size=3) * sigma
    for i in range(1, T):
        coloured[i] = rho * coloured[i - 1] + innovations[i]

    results = {}
    for name, noise in (("white", white), ("coloured", coloured)):
        est = truth @ lie.SO3.exp(jnp.asarray(noise))
        sel = smoothing.select_sigma(est, t)
        smoothed = smoothing.smooth(est, times=t, sigma=sel.sigma) if sel.sigma > 0 else est
        results[name] = (sel, _rms_deg(est, truth), _rms_deg(smoothed, truth))
    sel, before, after = results["white"]
    # White noise: estimated at about its size and mostly removed.
    assert 0.7 * before < np.rad2deg(sel.noise_rotation) < 1.3 * before
    assert sel.sigma >= 0.02 and after < 0.4 * before
    sel, before, after = results["coloured"]
    # The same level, correlated: it looks like signal (a fraction of it is seen as
    # noise), σ stays at the smallest candidates and the error is kept.
    assert np.rad2deg(sel.noise_rotation) < 0.3 * before
    assert sel.sigma <= 0.01 and after > 0.9 * before
