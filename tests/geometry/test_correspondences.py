"""Point sampling and correspondence selection at any image size (issue 13 item 5).

cv2.remap refuses maps with a side >= SHRT_MAX, so sampling N > 32766 points through a 1 x N
map crashed select_correspondences on full-size KITTI (1241x376: 116 560 candidates at
stride 2). These tests use more points than that and check the samples against a direct
numpy bilinear interpolation.
"""
import cv2
import numpy as np
import pytest

from hybrid_vo.geometry import correspondences as corr_mod
from hybrid_vo.geometry.correspondences import sample_bilinear, select_correspondences

H, W = 376, 1241  # KITTI odometry full size


def direct_bilinear(field, x, y, quant=32):
    """Reference: bilinear interpolation with clamped (replicated) borders in float64, at
    coordinates rounded to 1/quant px as cv2.remap's fixed-point INTER_LINEAR does (None:
    exact; OpenCV 5.1 samples one-channel float images at exact coordinates, two-channel ones
    at 1/32 px)."""
    f = np.asarray(field, np.float64)
    if f.ndim == 2:
        f = f[..., None]
    h, w = f.shape[:2]
    x = np.asarray(x, np.float64)
    y = np.asarray(y, np.float64)
    if quant:
        x, y = np.round(x * quant) / quant, np.round(y * quant) / quant
    x0, y0 = np.floor(x), np.floor(y)
    ax, ay = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)

    def g(yy, xx):
        return f[np.clip(yy, 0, h - 1), np.clip(xx, 0, w - 1)]

    return ((1 - ax) * (1 - ay) * g(y0, x0) + ax * (1 - ay) * g(y0, x0 + 1)
            + (1 - ax) * ay * g(y0 + 1, x0) + ax * ay * g(y0 + 1, x0 + 1))


def assert_same_as_direct(s, field, x, y, atol=1e-4):
    """s equals the direct interpolation at exact or at 1/32 px coordinates (whichever this
    OpenCV build uses for the field's channel count) to ``atol``."""
    err = min(np.abs(s - direct_bilinear(field, x, y, quant=q)).max() for q in (None, 32))
    assert err < atol, err


def test_one_row_remap_really_fails_beyond_shrt_max():
    # the trap itself: if OpenCV ever lifts the limit this documents it
    f = np.zeros((H, W, 2), np.float32)
    m = np.zeros((1, 40000), np.float32)
    with pytest.raises(cv2.error):
        cv2.remap(f, m, m, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def test_sample_bilinear_many_points_matches_direct():
    rng = np.random.default_rng(0)
    field = rng.uniform(-10, 10, (H, W, 2)).astype(np.float32)
    n = 120_000                                   # > 32767, not a multiple of REMAP_COLS
    x = rng.uniform(-3, W + 2, n).astype(np.float32)   # some outside: replicated border
    y = rng.uniform(-3, H + 2, n).astype(np.float32)
    s = sample_bilinear(field, x, y)
    assert s.shape == (n, 2) and s.dtype == np.float32
    assert_same_as_direct(s, field, x, y)
    # and within the 1/32 px quantisation of the exact interpolation (slope <= 20 per px
    # along each axis, coordinates off by up to 1/64 px in each)
    assert np.abs(s - direct_bilinear(field, x, y, quant=None)).max() <= 2 * 20.0 / 64 + 1e-4


def test_sample_bilinear_single_channel_and_constant_border():
    rng = np.random.default_rng(1)
    field = rng.uniform(0, 1, (H, W)).astype(np.float32)
    x = np.r_[rng.uniform(0, W - 1, 50_000), -5.0, W + 5.0].astype(np.float32)
    y = np.r_[rng.uniform(0, H - 1, 50_000), 10.0, 10.0].astype(np.float32)
    s = sample_bilinear(field, x, y, border=cv2.BORDER_CONSTANT, border_value=np.nan)
    assert s.shape == (50_002, 1)
    assert_same_as_direct(s[:-2], field, x[:-2], y[:-2])
    assert np.isnan(s[-2:]).all()


def test_sample_bilinear_same_as_one_row_map_below_the_limit():
    # below the limit the old 1 x N map worked: the folded maps give the very same numbers
    rng = np.random.default_rng(2)
    field = rng.uniform(-5, 5, (96, 320, 2)).astype(np.float32)
    n = 30_000
    x = rng.uniform(0, 319, n).astype(np.float32)
    y = rng.uniform(0, 95, n).astype(np.float32)
    old = cv2.remap(field, x.reshape(1, -1), y.reshape(1, -1), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE).reshape(-1, 2)
    np.testing.assert_array_equal(sample_bilinear(field, x, y), old)


def test_sample_bilinear_chunks_when_rows_would_exceed_the_limit(monkeypatch):
    monkeypatch.setattr(corr_mod, "REMAP_COLS", 7)
    monkeypatch.setattr(corr_mod, "_REMAP_MAX_ROWS", 5)   # chunks of 35 points
    rng = np.random.default_rng(3)
    field = rng.uniform(-1, 1, (20, 30, 2)).astype(np.float32)
    x = rng.uniform(0, 29, 1000).astype(np.float32)
    y = rng.uniform(0, 19, 1000).astype(np.float32)
    assert_same_as_direct(sample_bilinear(field, x, y), field, x, y)
    assert sample_bilinear(field, x[:0], y[:0]).shape == (0, 2)


def test_sample_bilinear_bad_input():
    with pytest.raises(ValueError, match="differ"):
        sample_bilinear(np.zeros((4, 4), np.float32), np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="sides"):
        sample_bilinear(np.zeros((4, 40000), np.float32), np.zeros(3), np.zeros(3))


def _full_size_scene(rng):
    """A smooth flow field over a full-size frame, its exact inverse as the backward flow, and
    a 200 x 300 px block whose forward flow is 3 px wrong (fails the check)."""
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float32)
    fw = np.stack([0.01 * (uu - W / 2) + 1.0, 0.01 * (vv - H / 2)], axis=-1).astype(np.float32)
    # backward flow at x' = x + fw(x) is -fw(x): invert the affine map exactly
    a, bu, bv = 1.01, 1.0 - 0.01 * W / 2, -0.01 * H / 2
    bw = np.stack([(uu - bu) / a - uu, (vv - bv) / a - vv], axis=-1).astype(np.float32)
    bad = np.zeros((H, W), bool)
    bad[100:300, 400:700] = True
    fw_bad = fw.copy()
    fw_bad[bad, 0] += 3.0
    depth = rng.uniform(5, 40, (H, W)).astype(np.float32)
    return fw_bad, bw, depth, bad


def test_select_correspondences_full_size_matches_direct_fb_check():
    rng = np.random.default_rng(4)
    fw, bw, depth, bad = _full_size_scene(rng)
    corr = select_correspondences(fw, depth, flow_bw=bw)   # crashed in cv2.remap before
    # the wrong block covers 3 x 2 whole cells of the 16 x 6 grid (77.6 x 62.7 px each)
    assert corr.cells == 16 * 6 - 6 and len(corr) == 90 * 6
    iu, iv = corr.uv_k[:, 0].astype(int), corr.uv_k[:, 1].astype(int)
    assert not bad[iv, iu].any()                     # the wrong block never gets through
    # every score is the forward-backward error computed directly at the chosen pixel
    bw_at = direct_bilinear(bw, corr.uv_k1[:, 0], corr.uv_k1[:, 1])
    direct = np.linalg.norm(fw[iv, iu].astype(np.float64) + bw_at, axis=1)
    np.testing.assert_allclose(corr.score, direct, atol=1e-3)
    np.testing.assert_allclose(corr.depth, depth[iv, iu], rtol=1e-6)


def test_select_correspondences_full_size_same_choice_as_exact_sampling():
    # the candidates kept by the fold-and-remap check are those a direct numpy check keeps
    rng = np.random.default_rng(5)
    fw, bw, depth, bad = _full_size_scene(rng)
    o = 1
    vv, uu = np.mgrid[o:H:2, o:W:2]
    f = fw[vv, uu].reshape(-1, 2).astype(np.float64)
    u1, v1 = uu.ravel() + f[:, 0], vv.ravel() + f[:, 1]
    inside = (u1 >= 1) & (u1 <= W - 2) & (v1 >= 1) & (v1 <= H - 2)
    b = direct_bilinear(bw, u1, v1)
    err = np.linalg.norm(f + b, axis=1)
    ok = inside & (err < 1.0 + 0.05 * (np.linalg.norm(f, axis=1) + np.linalg.norm(b, axis=1)))
    assert ok.sum() > 32767                          # more survivors than one remap row holds
    corr = select_correspondences(fw, depth, flow_bw=bw, per_cell=10 ** 6)
    assert len(corr) == int(ok.sum())


def test_select_correspondences_rejects_mismatched_backward_flow():
    fw = np.zeros((40, 60, 2), np.float32)
    with pytest.raises(ValueError, match="flow_bw"):
        select_correspondences(fw, np.ones((40, 60), np.float32), flow_bw=np.zeros((40, 61, 2)))


def _road_views(step=1.0, h=1.65, ss=3, seed=1):
    """Two 320x96 views of a textured road plane (camera h above it, level), the second
    ``step`` m further on, and the plane's depth in the first: perspective makes the texture
    finer towards the horizon, so a patch's upper rows carry more gradient than its lower ones
    while the lower ones move more (supersampled ss x ss)."""
    from hybrid_vo.geometry.camera import Intrinsics

    intr = Intrinsics(185.0, 183.0, 160.0, 47.0, 320, 96)
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.random((2048, 512)).astype(np.float32), (0, 0), 1.5)
    tex = (tex - tex.min()) / np.ptp(tex)

    def view(z0):
        u, v = np.meshgrid((np.arange(320 * ss) + 0.5) / ss - 0.5, (np.arange(96 * ss) + 0.5) / ss - 0.5)
        with np.errstate(divide="ignore"):
            Z = np.where(v > intr.cy + 2, h * intr.fy / (v - intr.cy), np.nan)
        X = (u - intr.cx) * Z / intr.fx
        # 50 texels a metre, the road's texture along x and z (+ z0 for the camera's advance)
        mx, my = (X * 50 + 256).astype(np.float32), ((Z + z0) * 50).astype(np.float32)
        img = cv2.remap(tex, np.nan_to_num(mx, nan=-1), np.nan_to_num(my, nan=-1), cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_CONSTANT, borderValue=0.5)
        return np.clip(30 + 200 * cv2.resize(img, (320, 96), interpolation=cv2.INTER_AREA), 0, 255).astype(np.uint8)

    v = np.arange(96)[:, None] * np.ones((1, 320))
    with np.errstate(divide="ignore"):
        depth = np.where(v > intr.cy + 2, h * intr.fy / (v - intr.cy), 0.0)
    return intr, view(0.0), view(step), depth


def test_rigid_warp_jacobian_of_a_frontal_plane_is_the_zoom():
    from hybrid_vo.geometry.camera import Intrinsics
    from hybrid_vo.geometry.correspondences import rigid_warp_jacobian

    intr = Intrinsics(185.0, 183.0, 160.0, 47.0, 320, 96)
    depth = np.full((96, 320), 10.0)
    depth[:, :20] = 0.0                                    # invalid depth: identity there
    T = np.eye(4)
    T[2, 3] = 1.0                                          # camera k+1 1 m ahead
    uv = np.array([[100.0, 30.0], [250.0, 80.0], [10.0, 50.0]])
    J = rigid_warp_jacobian(uv, depth, intr, T)
    np.testing.assert_allclose(J[:2], np.broadcast_to(np.eye(2) * 10.0 / 9.0, (2, 2, 2)), rtol=1e-6)
    np.testing.assert_array_equal(J[2], np.eye(2))


def test_refine_with_warp_removes_lk_bias_on_the_road():
    """LK (translation only) misreads the road's motion by a bias that depends on the texture;
    with the patch deformation of the rigid warp the targets are unbiased."""
    from hybrid_vo.geometry.camera import backproject, project
    from hybrid_vo.geometry.correspondences import (Correspondences, refine_with_klt, refine_with_warp,
                                                    rigid_warp_jacobian)

    intr, img0, img1, depth = _road_views(step=1.0)
    T = np.eye(4)
    T[2, 3] = 1.0
    vs, us = np.mgrid[60:88:3, 20:300:8]
    uv = np.stack([us.ravel(), vs.ravel()], 1).astype(float)
    X = backproject(depth[vs.ravel(), us.ravel()], intr, uv)
    true = project(X - T[:3, 3], intr)[0]
    start = uv + 0.5 * (true - uv)                         # a dense flow that under-reads (DIS on the road)
    c0 = Correspondences(uv, start, depth[vs.ravel(), us.ravel()], np.zeros(len(uv)), 1)
    lk = refine_with_klt(c0, img0, img1, win=7, levels=2, fb_px=1.0)
    warped = refine_with_warp(lk, img0, img1, rigid_warp_jacobian(lk.uv_k, depth, intr, T), win=7)
    assert len(warped) > 0.8 * len(lk) > 0.3 * len(uv)

    def along(c):   # median signed error along the true motion, as a fraction of it (< 0: short)
        X = backproject(c.depth, intr, c.uv_k)
        t = project(X - T[:3, 3], intr)[0]
        m = t - c.uv_k
        return float(np.median(np.sum((c.uv_k1 - t) * m, 1) / np.sum(m * m, 1)))

    assert abs(along(lk)) > 0.005                          # LK misreads the road (here 1.6 % long)
    assert abs(along(warped)) < 0.4 * abs(along(lk))
