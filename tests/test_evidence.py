"""Evidence maps: the paper's filter bank, the ridge response, tiles, sampling."""

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from sagjax import _evidence as ev


def _line_image(H=200, W=300, y0=100.3, contrast=40.0, width=0.6, edge_at=None, edge=80.0):
    """A horizontal dark line of sub-pixel width (area coverage) + optional step edge."""
    yy = np.arange(H)[:, None] + np.zeros((1, W))
    lo = np.clip(yy - 0.5, y0 - width / 2, y0 + width / 2)
    hi = np.clip(yy + 0.5, y0 - width / 2, y0 + width / 2)
    img = 200.0 - contrast * (hi - lo)
    if edge_at is not None:
        img = img - edge * (yy >= edge_at)
    return cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.8)


def test_paper_kernels_shape_and_zero_sum():
    ks = ev.paper_kernels()
    assert len(ks) == 13
    np.testing.assert_array_equal(ks[0][4:7, :], np.array([[-1] * 11, [2] * 11, [-1] * 11]))
    assert np.all(ks[0][:4] == 0) and np.all(ks[0][7:] == 0)
    for k in ks:
        assert abs(float(k.sum())) < 1e-4
    np.testing.assert_allclose(ks[0], ks[12], atol=1e-5)  # 0 and 180 degrees coincide


def test_paper_response_peaks_on_line_but_also_answers_edges():
    img = _line_image(edge_at=160)
    G = ev.paper_response(img)
    col = G[:, 150]
    assert abs(int(np.argmax(col[:140])) - 100) <= 1
    # The paper's filter answers an 80-level edge more strongly than the faint line.
    assert col[150:170].max() > col[95:106].max()


def test_ridge_response_prefers_thin_lines_over_edges():
    img = _line_image(edge_at=160)
    R = ev.ridge_response(img, 1.2)
    col = R[:, 150]
    assert abs(int(np.argmax(col)) - 100) <= 1
    assert col[150:170].max() < 0.25 * col[95:106].max()


def test_ridge_response_both_polarities():
    dark = _line_image(contrast=40.0)
    bright = _line_image(contrast=-40.0)
    a, b = ev.ridge_response(dark, 1.2)[:, 150], ev.ridge_response(bright, 1.2)[:, 150]
    assert int(np.argmax(a)) == int(np.argmax(b)) == 100
    np.testing.assert_allclose(a.max(), b.max(), rtol=1e-3)


def test_tiled_map_equals_whole_image_filter():
    rng = np.random.default_rng(0)
    img = rng.normal(100, 20, (300, 420)).astype(np.float32)
    full = ev.ridge_response(img, 1.5)
    keys = np.array([[0, 0], [0, 1], [2, 3], [4, 6], [1, 5]])
    tm = ev.build_tiled_map(img, keys, lambda c: ev.ridge_response(c, 1.5), ev.ridge_margin_px(1.5))
    T = tm.tile_px
    for iy, ix in keys:
        r = np.arange(iy * T, min((iy + 1) * T, 300))
        c = np.arange(ix * T, min((ix + 1) * T, 420))
        rr, cc = np.meshgrid(r, c, indexing="ij")
        inner = (rr > 8) & (cc > 8) & (rr < 291) & (cc < 411)  # away from image borders
        got = tm.lookup_int(rr, cc)
        np.testing.assert_allclose(got[inner], full[rr, cc][inner], rtol=1e-4, atol=1e-3)
    # Tiles not stored read as zero.
    assert tm.lookup_int(np.array([150]), np.array([20]))[0] == 0.0


def test_sampling_bilinear_and_gradient():
    rng = np.random.default_rng(1)
    img = rng.normal(0, 1, (130, 200)).astype(np.float32)
    keys = np.array([[iy, ix] for iy in range(3) for ix in range(4)])
    tm = ev.build_tiled_map(img, keys, lambda c: c.copy(), 0)
    index, tiles = tm.arrays()
    pts = jnp.asarray(rng.uniform([1, 1], [190, 125], (50, 2)))
    with jax.enable_x64(True):
        a = np.asarray(ev.sample_tiled(index, tiles, pts))
        b = np.asarray(ev.sample_dense(jnp.asarray(img), pts))
        np.testing.assert_allclose(a, b, atol=1e-5)
        x0, y0 = np.floor(np.asarray(pts)).astype(int).T
        fx, fy = np.asarray(pts)[:, 0] - x0, np.asarray(pts)[:, 1] - y0
        ref = (img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx) * (1 - fy) + (
            img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
        ) * fy
        np.testing.assert_allclose(a, ref, atol=1e-5)
        # Outside the image: zero.
        assert float(ev.sample_dense(jnp.asarray(img), jnp.array([[-3.0, 5.0]]))[0]) == 0.0


def test_padding_for_jit_buckets_changes_no_sample():
    """The index padded to its bucket (`TiledMap.arrays`) and a dense map padded
    with its size passed give the unpadded samples and gradients exactly, at
    points inside, on the last row and column, in the partial last tile and
    off the image on every side."""
    rng = np.random.default_rng(2)
    img = rng.normal(0, 1, (130, 200)).astype(np.float32)
    keys = np.array([[iy, ix] for iy in range(3) for ix in range(4) if (iy + ix) % 3])
    tm = ev.build_tiled_map(img, keys, lambda c: c.copy(), 0)
    index, tiles = tm.arrays()
    assert index.shape == (ev.INDEX_MIN_TILES, ev.INDEX_MIN_TILES) != tm.index.shape
    padded = jnp.asarray(ev.pad_to(img, (256, 512)))
    edge = [[199.0, 129.0], [199.0, 60.2], [80.4, 129.0], [198.7, 128.6]]
    off = [[-0.5, 40.0], [50.0, -2.0], [230.5, 70.0], [70.0, 170.0], [300.0, 300.0], [-9.0, -9.0]]
    pts = np.concatenate([rng.uniform([0, 0], [200, 130], (40, 2)), edge, off])
    with jax.enable_x64(True):
        pts = jnp.asarray(pts)
        tiled = [(index, tiles), (jnp.asarray(tm.index), tiles)]
        a, b = (ev.sample_tiled(i, t, pts) for i, t in tiled)
        np.testing.assert_array_equal(a, b)
        ga, gb = (
            jax.grad(lambda q, i=i, t=t: ev.sample_tiled(i, t, q).sum())(pts) for i, t in tiled
        )
        np.testing.assert_array_equal(ga, gb)
        shape = jnp.array([130, 200], jnp.int32)
        c, d = ev.sample_dense(padded, pts, shape), ev.sample_dense(jnp.asarray(img), pts)
        np.testing.assert_array_equal(c, d)
        assert np.all(np.asarray(d)[-len(off) :] == 0.0)
        gc = jax.grad(lambda q: ev.sample_dense(padded, q, shape).sum())(pts)
        gd = jax.grad(lambda q: ev.sample_dense(jnp.asarray(img), q).sum())(pts)
        np.testing.assert_array_equal(gc, gd)


def test_bucket_sizes():
    assert [ev.bucket_px(n, 128) for n in (1, 94, 128, 129)] == [128, 128, 128, 256]
    assert ev.bucket_px(1706, 1024) == 2048


def test_tiles_near_points_covers_band():
    pts = np.column_stack([np.linspace(10, 900, 500), np.linspace(300, 320, 500)])
    keys = ev.tiles_near_points(pts, 20.0, (600, 1000))
    rows = set(keys[:, 0].tolist())
    assert rows <= {4, 5}
    assert set(keys[:, 1].tolist()) == set(range(0, 15))


def test_line_derivatives_give_the_ridge_response_across_the_lines_own_normal():
    # Across its own normal the oriented strength of a line is the isotropic
    # ridge response (both are the Hessian's largest eigenvalue minus the
    # edge penalty); along it (normal rotated 90 degrees) it is ~0.
    img = _line_image(contrast=40.0, width=0.8)
    hxx, hxy, hyy, pen = ev.line_derivatives(img, 1.2)
    iso = ev.ridge_response(img, 1.2)
    across = np.maximum(np.abs(hyy) - pen, 0.0)  # normal (0, 1): the line is horizontal
    along = np.maximum(np.abs(hxx) - pen, 0.0)  # normal (1, 0)
    np.testing.assert_allclose(across[95:106, 150], iso[95:106, 150], rtol=1e-3, atol=1e-3)
    assert along[95:106, 150].max() < 0.05 * iso[95:106, 150].max()
    assert np.all(np.abs(hxy[95:106, 150]) < 1e-3 * iso[95:106, 150].max())
