"""PnP/RANSAC stream on analytic scenes: exact recovery, outliers, covariance calibration,
stationary and degenerate cases."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.geometry.camera import Intrinsics, backproject, project
from hybrid_vo.geometry.correspondences import forward_backward_error, select_correspondences
from hybrid_vo.geometry.pnp import estimate_relative_pose, solve_pnp
from hybrid_vo.geometry.pnp_types import PnPConfig
from hybrid_vo.geometry.pnp_covariance import reprojection_jacobian
from hybrid_vo.geometry.se3 import invert, pose_from_xyz_euler, so3_exp, so3_log

INTR = Intrinsics(fx=180.0, fy=180.0, cx=159.5, cy=47.5, width=320, height=96)


def street_depth(intr: Intrinsics = INTR, cam_h: float = 1.65, half_width: float = 7.0,
                 far: float = 80.0) -> np.ndarray:
    """Depth of a straight street: ground at y = cam_h, walls at x = +-half_width, sky beyond
    ``far`` (0 = invalid)."""
    rays = backproject(np.ones((intr.height, intr.width)), intr)
    x, y = rays[..., 0], rays[..., 1]
    with np.errstate(divide="ignore"):
        zg = np.where(y > 1e-6, cam_h / y, np.inf)
        zw = np.where(np.abs(x) > 1e-6, half_width / np.abs(x), np.inf)
    z = np.minimum(zg, zw)
    z[z > far] = 0.0
    # wall tops at 10 m height: above them is sky
    wall_y = y * z
    z[(z == zw) & (wall_y < -10.0)] = 0.0
    return z.astype(np.float32)


def exact_flow(depth: np.ndarray, T_rel: np.ndarray, intr: Intrinsics = INTR) -> np.ndarray:
    """Flow k->k+1 of a static scene with depth of frame k under motion T_rel (k+1 in k)."""
    P = backproject(depth, intr)
    P1 = P @ invert(T_rel)[:3, :3].T + invert(T_rel)[:3, 3]
    uv1, _ = project(P1, intr)
    uv = np.stack(np.meshgrid(np.arange(intr.width), np.arange(intr.height)), -1)
    return (uv1 - uv).astype(np.float32)


def backward_flow_for(flow_fw: np.ndarray) -> np.ndarray:
    """A backward flow consistent with flow_fw at the forward targets (nearest splat)."""
    H, W = flow_fw.shape[:2]
    bw = np.full_like(flow_fw, 0.0)
    uv = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).astype(np.float32)
    t = np.rint(uv + flow_fw).astype(int)
    ok = (t[..., 0] >= 0) & (t[..., 0] < W) & (t[..., 1] >= 0) & (t[..., 1] < H)
    bw[t[ok][:, 1], t[ok][:, 0]] = -flow_fw[ok]
    return bw


MOTION = pose_from_xyz_euler(np.array([0.05, -0.01, 1.1]), np.array([0.02, 0.004, -0.003]))


def _pose_err(T_est, T_gt):
    return (np.linalg.norm(so3_log(T_est[:3, :3] @ T_gt[:3, :3].T)),
            np.linalg.norm(T_est[:3, 3] - T_gt[:3, 3]))


def test_exact_flow_and_depth_recover_motion():
    depth = street_depth()
    flow = exact_flow(depth, MOTION)
    for method in ("pnp", "essential", "auto"):
        res = estimate_relative_pose(flow, depth, INTR, cfg=PnPConfig(method=method))
        assert res.ok and res.status == "ok", res
        dr, dt = _pose_err(res.T_rel, MOTION)
        assert dr < 1e-4 and dt < 1e-3
        # the essential modes also take pixels without depth (here the sky, whose test
        # "flow" of a zero depth is meaningless): those are outliers
        assert res.n_inliers >= (0.9 if method == "pnp" else 0.8) * res.n_points
        assert res.cov.shape == (6, 6)
        assert np.all(np.linalg.eigvalsh(res.cov) > 0)


def test_direction_convention_is_camera_k1_in_k():
    """Forward motion must come out as +z (not -z, the inverse of OpenCV's output)."""
    depth = street_depth()
    T = pose_from_xyz_euler(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    res = estimate_relative_pose(exact_flow(depth, T), depth, INTR)
    assert res.ok and res.T_rel[2, 3] == pytest.approx(1.0, abs=1e-3)


def test_outlier_flow_is_rejected_by_ransac():
    rng = np.random.default_rng(0)
    depth = street_depth()
    flow = exact_flow(depth, MOTION)
    bad = rng.random(depth.shape) < 0.3
    flow[bad] += rng.uniform(-8, 8, size=(bad.sum(), 2)).astype(np.float32)
    # no backward flow: ranking by local median consistency, then RANSAC
    res = estimate_relative_pose(flow, depth, INTR)
    assert res.ok
    dr, dt = _pose_err(res.T_rel, MOTION)
    assert dr < 2e-3 and dt < 0.02
    assert res.n_inliers < res.n_points  # some outliers were seen and rejected


def test_forward_backward_check_drops_inconsistent_pixels():
    depth = street_depth()
    flow = exact_flow(depth, MOTION)
    bw = backward_flow_for(flow)
    err = forward_backward_error(flow, bw)
    good = np.isfinite(err) & (err < 1.0)
    assert good[depth > 0].mean() > 0.3  # the splatted backward flow has holes
    flow_bad = flow.copy()
    flow_bad[:, :160] += 5.0  # left half inconsistent with the backward flow
    corr = select_correspondences(flow_bad, depth, flow_bw=bw, fb_thresh=1.0)
    assert len(corr) > 50 and np.all(corr.uv_k[:, 0] >= 155)


def test_moving_mask_and_invalid_depth_are_never_selected():
    depth = street_depth()
    flow = exact_flow(depth, MOTION)
    moving = np.zeros(depth.shape, bool)
    moving[40:80, 100:200] = True
    corr = select_correspondences(flow, depth, moving_mask=moving, max_depth=50.0)
    u, v = corr.uv_k[:, 0].astype(int), corr.uv_k[:, 1].astype(int)
    assert not moving[v, u].any()
    assert np.all(depth[v, u] > 0) and np.all(corr.depth < 50.0)
    # grid spreading: many cells, bounded count per cell
    assert corr.cells >= 40 and len(corr) <= corr.cells * 6


def scattered_scene(rng: np.random.Generator, T_rel: np.ndarray, n: int = 335, depth=(4.0, 60.0),
                    intr: Intrinsics = INTR) -> tuple[np.ndarray, np.ndarray]:
    """n points of camera k (N, 3) at pixels uniform over the image and depths uniform in
    ``depth`` (m), kept where they stay in view of camera k+1 under T_rel (k+1 in k), with
    their exact pixels (N, 2) in k+1: issue 14's 335-point PnP scene."""
    Ti = invert(T_rel)
    X, uv = np.zeros((0, 3)), np.zeros((0, 2))
    while len(X) < n:
        pix = rng.uniform([0, 0], [intr.width, intr.height], (4 * n, 2))
        P = backproject(rng.uniform(*depth, 4 * n), intr, pix)
        P1 = P @ Ti[:3, :3].T + Ti[:3, 3]
        uv1, _ = project(P1, intr)
        vis = (P1[:, 2] > 0.5) & np.all((uv1 >= 0) & (uv1 < [intr.width, intr.height]), axis=1)
        X, uv = np.vstack([X, P[vis]]), np.vstack([uv, uv1[vis]])
    return X[:n], uv[:n]


def trimmed_nees_factor(a: float) -> float:
    """Mean-NEES factor of a least-squares fit on the points whose 2-D residual is below
    a * sigma (re-scored at the fit until the set settles), against sigma^2 (J^T J)^-1 on that
    set: A P / B^2 with P = 1 - e^(-a^2/2) the kept share, A = E[x^2; kept] / sigma^2 and
    B = P - (a^2/2) e^(-a^2/2) the expected slope of the clipped residual (points crossing the
    threshold as the pose moves). 1.24 at a = 0.7 / 0.3 px."""
    q = np.exp(-a * a / 2)
    P, A, B = 1 - q, 0.5 * (2 - (a * a + 2) * q), 1 - q - 0.5 * a * a * q
    return A * P / B**2


TURN = pose_from_xyz_euler(np.array([0.1, -0.02, 1.0]), np.array([0.05, 0.3, 0.08]))  # 17 deg yaw


def test_pnp_refits_on_final_inliers_and_covariance_describes_that_fit():
    """Issue 14 item 4: 335 points at 4-60 m, 0.3 px noise, default threshold, a 17 degree
    turn. The pose must be the least-squares fit of the final inliers (one LM on RANSAC's set,
    re-scored: translation RMS 0.020 m, raw NEES 26; one refit: 0.009 m, 10.8; converged:
    0.0064 m, 7.9) and the raw covariance must be in camera k's axes (R^T instead of R: NEES
    in the hundreds). The mean NEES of 150 trials (std sqrt(12/150) = 0.28 for a calibrated
    one) is held within 1.2 of 6 times the hard threshold's factor (7.4, see
    trimmed_nees_factor: the 0.7 px gate at 0.3 px noise truncates the residuals)."""
    rng = np.random.default_rng(0)
    X, uv1 = scattered_scene(rng, TURN)
    cfg = PnPConfig(cov_scale_rot=1.0, cov_scale_trans=1.0, depth_scale_sigma=0.0)   # raw, default ransac_px
    assert cfg.ransac_px == 0.7 and cfg.min_pixel_sigma == 0.3
    rng = np.random.default_rng(1)
    nees, t2 = [], []
    for _ in range(150):
        res = solve_pnp(X, uv1 + rng.normal(0, 0.3, uv1.shape), INTR, cfg)
        assert res.ok
        e = np.r_[so3_log(TURN[:3, :3] @ res.T_rel[:3, :3].T), TURN[:3, 3] - res.T_rel[:3, 3]]
        nees.append(e @ np.linalg.solve(res.cov, e))
        t2.append(e[3:] @ e[3:])
    expected = 6.0 * trimmed_nees_factor(0.7 / 0.3)
    assert np.sqrt(np.mean(t2)) < 0.0075, np.sqrt(np.mean(t2))
    assert abs(np.mean(nees) - expected) < 1.2, (np.mean(nees), expected)


def test_pnp_refit_rounds_zero_keeps_ransac_set():
    """refit_rounds=0: the LM fit of RANSAC's own set, and its inlier count is that set's."""
    rng = np.random.default_rng(2)
    X, uv1 = scattered_scene(rng, TURN)
    noisy = uv1 + rng.normal(0, 0.3, uv1.shape)
    r0 = solve_pnp(X, noisy, INTR, PnPConfig(refit_rounds=0))
    r4 = solve_pnp(X, noisy, INTR, PnPConfig())
    assert r0.ok and r4.ok and r4.n_inliers > r0.n_inliers
    with pytest.raises(ValueError, match="refine"):
        solve_pnp(X, noisy, INTR, PnPConfig(refine="bogus"))


@pytest.mark.parametrize("method, med_range", [("pnp", (5.35, 9.6)), ("essential", (4.0, 8.0))])
def test_covariance_is_calibrated_under_pixel_noise(method, med_range):
    """Monte Carlo NEES of the raw (frame-of-camera-k) covariance with Gaussian flow noise,
    exact depth (depth-scale term off) and the default RANSAC thresholds: the median of 100
    trials is near chi2(6)'s 5.35 (measured: pnp 7.8, essential 5.8). Ranking pixels by local
    consistency makes the chosen errors slightly correlated, so the raw covariance is somewhat
    over-confident; the stream's cov_scale_* settings calibrate that on data. (The frame and
    refit checks are in test_pnp_refits_on_final_inliers_and_covariance_describes_that_fit,
    whose motion turns enough for a frame error to show.)"""
    rng = np.random.default_rng(1)
    depth = street_depth()
    flow0 = exact_flow(depth, MOTION)
    cfg = PnPConfig(method=method, depth_scale_sigma=0.0, min_pixel_sigma=0.05, cov_scale_rot=1.0,
                    cov_scale_trans=1.0, essential_cov_scale_rot=1.0, essential_cov_scale_trans=1.0)
    nees = []
    for _ in range(100):
        flow = flow0 + rng.normal(0, 0.2, flow0.shape).astype(np.float32)
        res = estimate_relative_pose(flow, depth, INTR, cfg=cfg)
        assert res.ok and res.extras["method"] == method
        e = np.r_[so3_log(MOTION[:3, :3] @ res.T_rel[:3, :3].T), MOTION[:3, 3] - res.T_rel[:3, 3]]
        nees.append(e @ np.linalg.solve(res.cov, e))
    assert med_range[0] < np.median(nees) < med_range[1], np.median(nees)


def _smooth_depth_error(depth, amp=0.25, seed=4):
    """depth times a smooth random field exp(amp * n): the shape error of a learned depth."""
    import cv2

    rng = np.random.default_rng(seed)
    low = rng.normal(0.0, 1.0, (4, 8)).astype(np.float32)
    field = cv2.resize(low, (depth.shape[1], depth.shape[0]), interpolation=cv2.INTER_CUBIC)
    return depth * np.exp(amp * field)


def test_essential_mode_keeps_rotation_and_direction_under_depth_shape_error():
    """A depth with a 25 % smooth shape error bends PnP's rotation; the essential mode takes
    rotation and direction from the flow alone, so only its scale feels the depth."""
    depth = street_depth()
    flow = exact_flow(depth, MOTION)
    bad = _smooth_depth_error(depth)
    ess = estimate_relative_pose(flow, bad, INTR, cfg=PnPConfig(method="essential"))
    pnp = estimate_relative_pose(flow, bad, INTR, cfg=PnPConfig(method="pnp", ransac_px=3.0))
    assert ess.ok and pnp.ok
    r_ess, _ = _pose_err(ess.T_rel, MOTION)
    r_pnp, _ = _pose_err(pnp.T_rel, MOTION)
    assert np.degrees(r_ess) < 0.01 and r_ess < 0.2 * r_pnp
    t, t_gt = ess.T_rel[:3, 3], MOTION[:3, 3]
    assert t @ t_gt / (np.linalg.norm(t) * np.linalg.norm(t_gt)) > 1 - 1e-6
    assert np.linalg.norm(t) == pytest.approx(np.linalg.norm(t_gt), rel=0.2)  # the depth error, weighted


def test_auto_mode_falls_back_to_pnp_without_parallax():
    """A pure rotation has no parallax: the essential step cannot give a direction, auto mode
    solves it by PnP and says so; the essential mode alone fails explicitly."""
    depth = street_depth()
    turn = pose_from_xyz_euler(np.zeros(3), np.array([0.03, 0.0, 0.0]))
    turn[:3, 3] = [0.0, 0.0, 0.004]       # creeping: 4 mm, far below the essential's reach
    flow = exact_flow(depth, turn)
    auto = estimate_relative_pose(flow, depth, INTR, cfg=PnPConfig(method="auto"))
    assert auto.ok and auto.extras["method"] == "pnp"
    ess = estimate_relative_pose(flow, depth, INTR, cfg=PnPConfig(method="essential", stationary_px=0.0))
    assert not ess.ok and ess.status in ("low_parallax", "too_few_inliers", "degenerate")
    with pytest.raises(ValueError, match="method"):
        estimate_relative_pose(flow, depth, INTR, cfg=PnPConfig(method="bogus"))


def test_depth_scale_error_is_covered_by_depth_term():
    """Depth 5% too large scales the translation by 1.05; the depth-scale term makes that error
    plausible (NEES small), without it the covariance is over-confident."""
    depth = street_depth()
    flow = exact_flow(depth, MOTION)
    e_of = lambda r: np.r_[so3_log(MOTION[:3, :3] @ r.T_rel[:3, :3].T), MOTION[:3, 3] - r.T_rel[:3, 3]]
    pnp = lambda sigma: PnPConfig(method="pnp", depth_scale_sigma=sigma)
    with_term = estimate_relative_pose(flow, depth * 1.05, INTR, cfg=pnp(0.05))
    without = estimate_relative_pose(flow, depth * 1.05, INTR, cfg=pnp(0.0))
    assert with_term.T_rel[2, 3] == pytest.approx(1.05 * MOTION[2, 3], rel=1e-3)
    n_with = e_of(with_term) @ np.linalg.solve(with_term.cov, e_of(with_term))
    n_without = e_of(without) @ np.linalg.solve(without.cov, e_of(without))
    assert n_with < 12.6 < n_without  # 12.6: chi2(6) 95%
    # the essential mode's scale is the depth's too, its rotation exact
    ess = estimate_relative_pose(flow, depth * 1.05, INTR, cfg=PnPConfig(method="essential"))
    np.testing.assert_allclose(ess.T_rel[:3, 3], 1.05 * MOTION[:3, 3], rtol=2e-3, atol=2e-4)
    assert ess.extras["scale"] > 0 and _pose_err(ess.T_rel, MOTION)[0] < 1e-4


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    P_k = rng.uniform([-5, -2, 5], [5, 2, 30], size=(10, 3))
    T = MOTION

    def pix(T_rel):
        Ti = invert(T_rel)
        return project(P_k @ Ti[:3, :3].T + Ti[:3, 3], INTR)[0].ravel()

    Ti = invert(T)
    J = reprojection_jacobian(P_k @ Ti[:3, :3].T + Ti[:3, 3], INTR)
    eps = 1e-6
    for i in range(6):
        xi = np.zeros(6)
        xi[i] = eps
        E = np.eye(4)
        E[:3, :3] = so3_exp(xi[:3])
        E[:3, 3] = xi[3:]  # first order: Exp(xi) ~ (Exp(omega), v)
        num = (pix(T @ E) - pix(T)) / eps
        np.testing.assert_allclose(J[:, i], num, rtol=1e-3, atol=1e-3)


def test_stationary_car_gives_identity_flagged():
    depth = street_depth()
    flow = exact_flow(depth, pose_from_xyz_euler(np.array([0, 0, 0.005]), np.zeros(3)))
    res = estimate_relative_pose(flow, depth, INTR)
    assert res.ok and res.status == "stationary"
    np.testing.assert_allclose(res.T_rel, np.eye(4))
    assert np.sqrt(res.cov[5, 5]) < 0.1  # tight, but not zero


def test_failures_are_explicit_and_inflated():
    depth = street_depth()
    flow = exact_flow(depth, MOTION)
    # no valid depth at all
    res = estimate_relative_pose(flow, np.zeros_like(depth), INTR)
    assert not res.ok and res.status in ("too_few_points", "stationary") or res.status == "too_few_points"
    assert not res.ok
    assert np.sqrt(res.cov[5, 5]) >= 1.0
    # random flow: no consistent motion
    rng = np.random.default_rng(3)
    res = estimate_relative_pose(rng.uniform(-10, 10, flow.shape).astype(np.float32), depth, INTR)
    assert not res.ok and res.status in ("too_few_inliers", "degenerate", "implausible")
    # all points in one small patch: degenerate coverage
    d = np.zeros_like(depth)
    d[50:54, 10:14] = depth[50:54, 10:14]
    res = estimate_relative_pose(flow, d, INTR)
    assert not res.ok


def test_solve_pnp_too_few_points():
    res = solve_pnp(np.ones((5, 3)), np.ones((5, 2)), INTR)
    assert not res.ok and res.status == "too_few_points"


def test_translation_scale_fit_is_unbiased_by_flow_noise():
    """Scale from the reprojection of depth-lifted points: noisy flow leaves it unbiased (the
    median-ratio estimate on points above a parallax threshold is biased up by the selection)."""
    from hybrid_vo.geometry.pnp_essential import fit_translation_scale

    rng = np.random.default_rng(5)
    depth = street_depth()
    v, u = np.nonzero(depth > 0)
    pick = rng.choice(len(u), 600, replace=False)
    uv_k = np.column_stack([u[pick], v[pick]]).astype(float)
    X_k = backproject(depth[v[pick], u[pick]], INTR, uv_k)
    Ti = invert(MOTION)                        # X_1 = R X_0 + t
    R, t = Ti[:3, :3], Ti[:3, 3]
    uv1, _ = project(X_k @ R.T + t, INTR)
    est = []
    for _ in range(30):
        noisy = uv1 + rng.normal(0, 0.3, uv1.shape)
        s, rel = fit_translation_scale(X_k, noisy, R, t / np.linalg.norm(t), INTR, s0=0.5)
        est.append(s)
        assert 0 < rel < 0.05
    assert np.mean(est) == pytest.approx(np.linalg.norm(t), rel=0.005)


def test_keep_no_depth_selects_far_and_depthless_pixels_with_nan_depth():
    depth = street_depth()
    flow = exact_flow(street_depth(far=1e4), MOTION)      # flow defined everywhere but the sky
    strict = select_correspondences(flow, depth, max_depth=50.0)
    loose = select_correspondences(flow, depth, max_depth=50.0, keep_no_depth=True)
    assert np.all(np.isfinite(strict.depth)) and len(loose) > len(strict)
    nan = ~np.isfinite(loose.depth)
    u, v = loose.uv_k[nan, 0].astype(int), loose.uv_k[nan, 1].astype(int)
    assert nan.any() and np.all((depth[v, u] == 0) | (depth[v, u] >= 50.0))
    assert np.all((loose.depth[~nan] > 1.0) & (loose.depth[~nan] < 50.0))
