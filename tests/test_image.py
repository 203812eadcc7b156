"""lie.image.remap: bilinear resampling against OpenCV and a float64 numpy reference.

- uint8: against ``cv2.remap(..., cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)`` on
  the pixels whose source lies inside the image. OpenCV quantises the sub-pixel position
  to 1/32 pixel and blends in 15-bit fixed point; on maps whose positions lie on that
  1/32 grid its weights are exact, and the results agree to ≤ 1 grey level (rounding);
  on arbitrary positions the same ≤ 1 level holds for a smooth image (the positional
  quantisation moves the value by less than a level there).
- floats: against the same formula written in numpy float64 (w00 p00 + w01 p01 + w10 p10
  + w11 p11 with w00 = (1 − ax)(1 − ay), …): to a few ulps (XLA may contract a product
  and a sum into one fused multiply-add).
- the validity mask at the borders, broadcasting, chunked == unchunked, gradients.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import lie
from lie.image import remap, remap_in_chunks

H, W = 24, 32


def _maps(rng, shape=(H, W), margin=2.0, grid=None):
    """Source positions, mostly inside a (H, W) image, some outside."""
    u = rng.uniform(-margin, W - 1 + margin, size=shape)
    v = rng.uniform(-margin, H - 1 + margin, size=shape)
    if grid is not None:
        u, v = np.round(u * grid) / grid, np.round(v * grid) / grid
    return np.stack([u, v], axis=-1)


def _reference(images, maps, fill=0.0):
    """numpy float64 bilinear sampling, written independently (per pixel, vectorised)."""
    img = np.asarray(images, np.float64)
    h, w = img.shape[:2]
    x, y = maps[..., 0].astype(np.float64), maps[..., 1].astype(np.float64)
    valid = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    x, y = np.where(valid, x, 0), np.where(valid, y, 0)
    x0 = np.minimum(np.floor(x), max(w - 2, 0)).astype(int)
    y0 = np.minimum(np.floor(y), max(h - 2, 0)).astype(int)
    ax, ay = x - x0, y - y0
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    extra = (None,) * (img.ndim - 2)
    w00, w01 = ((1 - ax) * (1 - ay))[(..., *extra)], (ax * (1 - ay))[(..., *extra)]
    w10, w11 = ((1 - ax) * ay)[(..., *extra)], (ax * ay)[(..., *extra)]
    out = w00 * img[y0, x0] + w01 * img[y0, x1] + w10 * img[y1, x0] + w11 * img[y1, x1]
    return np.where(valid[(..., *extra)], out, fill), valid


def _cv2(image, maps):
    cv2 = pytest.importorskip("cv2")  # the `examples` extra
    m = maps.astype(np.float32)
    return cv2.remap(image, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)


def _agree(a, b):
    """uint8 results of two compiled programs (a batch and its frames, chunks, vmap):
    equal up to the rounding of a blend that lands within an ulp of a half level
    (XLA may contract a product and a sum differently in two programs): ≤ 1 level on at
    most 0.1 % of the values (identical on the machines tested)."""
    d = np.abs(np.asarray(a, int) - np.asarray(b, int))
    return np.shape(a) == np.shape(b) and d.max() <= 1 and np.mean(d > 0) <= 1e-3


def _inside(maps, margin=0.0):
    """Pixels whose source lies in the image with its four neighbours (OpenCV blends the
    border value in for sources within one pixel outside)."""
    x, y = maps[..., 0], maps[..., 1]
    return (x >= margin) & (x <= W - 1 - margin) & (y >= margin) & (y <= H - 1 - margin)


def test_uint8_against_opencv():
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    # on the 1/32 grid OpenCV's weights are exact: ≤ 1 level (rounding) anywhere inside
    maps = _maps(rng, grid=32).astype(np.float32)
    out, valid = remap(noise, maps)
    assert out.dtype == jnp.uint8 and out.shape == (H, W, 3) and valid.shape == (H, W)
    ref = _cv2(noise, maps)
    inside = _inside(maps)
    assert inside.sum() > 400
    assert np.array_equal(np.asarray(valid), _inside(maps))
    diff = np.abs(np.asarray(out, int) - ref.astype(int))[inside]
    assert diff.max() <= 1
    # arbitrary positions on a smooth image: ≤ 1 level
    yy, xx = np.mgrid[0:H, 0:W]
    smooth = np.stack([60 + 3 * xx, 40 + 5 * yy, 128 + 60 * np.sin(xx / 5.0 + yy / 7.0)], -1)
    smooth = np.round(smooth).astype(np.uint8)
    maps = _maps(rng).astype(np.float32)
    out, _ = remap(jnp.asarray(smooth), jnp.asarray(maps))
    diff = np.abs(np.asarray(out, int) - _cv2(smooth, maps).astype(int))[_inside(maps)]
    assert diff.max() <= 1
    # our uint8 result is the float64 reference rounded (halves up) except at ties
    want, _ = _reference(smooth, maps)
    assert np.abs(np.asarray(out, np.float64) - np.floor(want + 0.5)).max() <= 1
    assert np.mean(np.asarray(out, np.float64) == np.floor(want + 0.5)) > 0.999
    # invalid pixels are exactly the fill
    assert (np.asarray(out)[~_inside(maps)] == 0).all()


@pytest.mark.parametrize("dtype", [np.float32, np.float64], ids=lambda d: d.__name__)
def test_float_against_numpy(dtype):
    rng = np.random.default_rng(1)
    image = rng.normal(size=(H, W, 3)).astype(dtype)
    maps = _maps(rng).astype(dtype)
    out, valid = remap(image, maps, fill=-7.0)
    assert out.dtype == dtype
    want, want_valid = _reference(image.astype(np.float64), maps.astype(np.float64), fill=-7.0)
    assert np.array_equal(np.asarray(valid), want_valid)
    eps = np.finfo(dtype).eps
    np.testing.assert_allclose(np.asarray(out, np.float64), want, rtol=0, atol=8 * eps)
    assert (np.asarray(out)[~want_valid] == dtype(-7.0)).all()
    # the identity map reproduces the image bit for bit
    grid = lie.PinholeCamera(1.0, 1.0, 0.0, 0.0, width=W, height=H).pixel_grid(dtype)
    same, ok = remap(image, grid)
    assert np.asarray(ok).all() and np.array_equal(np.asarray(same), image)


def test_validity_at_the_borders():
    image = np.arange(H * W, dtype=np.float32).reshape(H, W)
    cases = [  # (u, v) → valid
        ((0.0, 0.0), True),
        ((W - 1.0, H - 1.0), True),
        ((W - 1.0, 0.0), True),
        ((W - 1 + 1e-3, 0.0), False),
        ((0.0, H - 1 + 1e-3), False),
        ((-1e-3, 3.0), False),
        ((3.0, -1e-3), False),
        ((np.nan, 3.0), False),
        ((3.0, np.inf), False),
        ((-np.inf, 3.0), False),
    ]
    maps = np.asarray([[c for c, _ in cases]], np.float32)
    for fill in (0.0, 5.5):
        out, valid = remap(image, maps, fill=fill)
        assert np.asarray(valid)[0].tolist() == [ok for _, ok in cases]
        o = np.asarray(out)[0]
        assert o[0] == 0.0 and o[1] == image[-1, -1] and o[2] == image[0, -1]
        assert (o[3:] == fill).all()
    # uint8 colour: per-channel fill
    rgb = np.zeros((H, W, 3), np.uint8) + 9
    out, _ = remap(rgb, maps, fill=(255, 0, 7))
    assert (
        np.asarray(out)[0, 3].tolist() == [255, 0, 7] and np.asarray(out)[0, 1].tolist() == [9] * 3
    )


def test_batches_channels_and_chunks():
    rng = np.random.default_rng(2)
    frames = rng.integers(0, 256, (5, H, W, 3), dtype=np.uint8)
    maps = _maps(rng, shape=(5, H, W)).astype(np.float32)
    out, valid = remap(frames, maps)
    assert out.shape == (5, H, W, 3) and valid.shape == (5, H, W)
    single = [np.asarray(remap(frames[i], maps[i])[0]) for i in range(5)]
    assert _agree(np.asarray(out), np.stack(single))
    # one map for every frame, and many maps for one frame
    shared, _ = remap(frames, maps[0])
    assert _agree(np.asarray(shared)[3], np.asarray(remap(frames[3], maps[0])[0]))
    many, _ = remap(frames[2], maps)
    assert _agree(np.asarray(many)[4], np.asarray(remap(frames[2], maps[4])[0]))
    # chunks of 2 (the last one padded) equal one call
    for im, mp in [(frames, maps), (frames, maps[0]), (frames[1], maps)]:
        whole, whole_valid = remap(im, mp)
        parts, parts_valid = remap_in_chunks(im, mp, chunk=2)
        assert isinstance(parts, np.ndarray)
        assert _agree(parts, np.asarray(whole))
        assert np.array_equal(parts_valid, np.asarray(whole_valid))
    pieces = list(lie.image.remap_chunks(frames, maps, chunk=2))
    assert [p[0] for p in pieces] == [0, 2, 4] and [len(p[1]) for p in pieces] == [2, 2, 1]
    assert _agree(pieces[2][1], np.asarray(out)[4:])
    # grayscale, one channel, five channels (the unpacked uint8 path), under vmap and jit
    gray = frames[..., 0]
    g, _ = remap(gray, maps)
    assert g.shape == (5, H, W) and _agree(np.asarray(g), np.asarray(out)[..., 0])
    one, _ = remap(frames[..., :1], maps)
    assert one.shape == (5, H, W, 1) and _agree(np.asarray(one)[..., 0], np.asarray(g))
    five = np.concatenate([frames, frames[..., :2]], axis=-1)
    f5, _ = remap(five, maps, channels=True)
    assert _agree(np.asarray(f5)[..., :3], np.asarray(out))
    mapped, _ = jax.vmap(remap)(jnp.asarray(frames), jnp.asarray(maps))
    compiled, _ = lie.compilation.kernel(remap)(frames, maps)
    assert _agree(np.asarray(mapped), np.asarray(out))
    assert _agree(np.asarray(compiled), np.asarray(out))


def test_one_pixel_wide_and_gradients():
    column = np.arange(6, dtype=np.float64).reshape(6, 1)
    maps = np.asarray([[[0.0, 2.25]], [[0.0, 5.0]], [[0.5, 1.0]]])
    out, valid = remap(column, maps, channels=False)
    assert np.asarray(valid)[:, 0].tolist() == [True, True, False]
    assert np.asarray(out)[:2, 0].tolist() == [2.25, 5.0]

    rng = np.random.default_rng(3)
    image = jnp.asarray(rng.normal(size=(H, W)))
    m0 = jnp.asarray([[[3.3, 4.6], [10.2, 20.9], [-5.0, 3.0]]])

    def f(m, img):
        return jnp.sum(remap(img, m, fill=0.0)[0] * jnp.asarray([[1.0, -2.0, 3.0]]))

    gm, gi = jax.grad(f, argnums=(0, 1))(m0, image)
    assert np.isfinite(np.asarray(gm)).all() and np.isfinite(np.asarray(gi)).all()
    assert np.asarray(gm)[0, 2].tolist() == [0.0, 0.0]  # invalid: no gradient
    h = 1e-6
    for i in range(2):
        for k in range(2):
            e = np.zeros(m0.shape)
            e[0, i, k] = h
            num = (float(f(m0 + e, image)) - float(f(m0 - e, image))) / (2 * h)
            assert abs(float(gm[0, i, k]) - num) < 1e-6
    # the image gradient is the bilinear weights
    np.testing.assert_allclose(float(gi[4, 3]), (1 - 0.3) * (1 - 0.6), rtol=1e-12)


def test_refusals():
    image = np.zeros((H, W, 3), np.uint8)
    maps = np.zeros((H, W, 2), np.float32)
    with pytest.raises(ValueError, match="`images`"):
        remap(image.astype(np.int16), maps)
    with pytest.raises(ValueError, match="`maps`"):
        remap(image, maps[..., :1])
    with pytest.raises(ValueError, match="`maps`"):
        remap(image, maps.astype(np.int32))
    with pytest.raises(ValueError, match="`fill`"):
        remap(image, maps, fill=300)
    with pytest.raises(ValueError, match="`fill`"):
        remap(image, maps, fill=(1, 2))
    with pytest.raises(ValueError, match=r"`images`.*`maps`"):
        remap(np.zeros((3, H, W, 3), np.uint8), np.zeros((2, H, W, 2), np.float32))
    with pytest.raises(ValueError, match="`chunk`"):
        remap_in_chunks(image[None], maps[None], chunk=0)
    with pytest.raises(ValueError, match="`chunk`"):
        lie.image.remap_chunks(image[None], maps[None], chunk=2.5)  # at the call, not later


def test_maps_made_in_the_same_program():
    """A map computed inside the caller's compiled program (a rotation homography per
    pixel) gives what the precomputed map gives (to rounding)."""
    cam = lie.PinholeCamera(30.0, 31.0, 15.5, 11.5, width=W, height=H)
    rotation = lie.SO3.exp(jnp.asarray([0.01, -0.02, 0.03]))
    frame = np.random.default_rng(4).integers(0, 256, (H, W, 3), dtype=np.uint8)

    def maps_of(r):
        h = lie.camera.rotation_homography(lie.SO3.identity(), r, cam)
        return lie.camera.apply_homography(h, cam.pixel_grid())

    fused = lie.compilation.kernel(lambda img, r: remap(img, maps_of(r)))(frame, rotation)
    apart = remap(frame, maps_of(rotation))
    # the two programs may round the maps' last bit differently (fused multiply-adds)
    assert np.abs(np.asarray(fused[0], int) - np.asarray(apart[0], int)).max() <= 1
    assert np.mean(np.asarray(fused[1]) != np.asarray(apart[1])) < 0.01
    assert 0.5 < float(np.mean(np.asarray(fused[1]))) < 1.0
