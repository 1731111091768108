"""The road-plane scale cue (hybrid_vo.geometry.road): plane fit, failure flags, tracker."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.geometry.camera import Intrinsics, backproject, project
from hybrid_vo.geometry.road import (RoadConfig, RoadTracker, angle_deg, check_config,
                                     dense_road_matches, fit_road_homography, fit_road_plane,
                                     normal_from_pitch, pitch_of,
                                     points_from_depth, points_from_two_view, road_region)
from hybrid_vo.geometry.se3 import so3_exp

H_CAM = 1.65
INTR = Intrinsics(185.0, 183.0, 160.0, 47.0, 320, 96)   # KITTI's camera at 320x96


def road_points(rng, n, normal, height=H_CAM, noise=0.01, z=(3.0, 18.0), half_width=3.5):
    """n points on the plane normal . X = height, spread over the road ahead, noisy."""
    ex = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    ex /= np.linalg.norm(ex)
    fwd = np.cross(ex, normal)
    fwd *= np.sign(fwd[2])
    P = (height * normal + np.outer(rng.uniform(-half_width, half_width, n), ex)
         + np.outer(rng.uniform(*z, n), fwd))
    return P + rng.normal(0.0, noise, P.shape)


def clutter(rng):
    """A wall on the right, a car box ahead (back face and roof) and points of a kerb top."""
    wall = np.column_stack([np.full(120, 4.0), rng.uniform(-2.0, 1.6, 120), rng.uniform(4, 16, 120)])
    back = np.column_stack([rng.uniform(-0.9, 0.9, 80), rng.uniform(0.2, 1.3, 80), np.full(80, 9.0)])
    roof = np.column_stack([rng.uniform(-0.9, 0.9, 40), np.full(40, 0.2), rng.uniform(9, 13, 40)])
    kerb = np.column_stack([np.full(40, -3.8), np.full(40, H_CAM - 0.12), rng.uniform(4, 15, 40)])
    return np.vstack([wall, back, roof, kerb])


def plane_depth(normal, height=H_CAM, intr=INTR):
    """(H, W) depth of the plane normal . X = height (0 where the ray misses it)."""
    rays = backproject(np.ones((intr.height, intr.width)), intr)
    nr = rays @ normal
    with np.errstate(divide="ignore"):
        return np.where(nr > 1e-6, height / nr, 0.0)


@pytest.mark.parametrize("unit", [0.2, 1.0, 7.0])
@pytest.mark.parametrize("pitch", [0.0, -0.03, 0.02])
def test_fit_recovers_the_plane_among_walls_cars_kerbs_and_noise(unit, pitch):
    rng = np.random.default_rng(3)
    n_true = normal_from_pitch(pitch, roll=0.004)
    road = road_points(rng, 400, n_true)
    X = np.vstack([road, clutter(rng)]) * unit
    # the prior is the configured pitch of another camera: 1 degree off
    cfg = RoadConfig(pitch_rad=pitch + np.radians(1.0))
    plane = fit_road_plane(X, None, cfg)
    assert plane.ok and plane.status == "ok"
    assert plane.height == pytest.approx(H_CAM * unit, rel=0.005)
    assert angle_deg(plane.normal, n_true) < 0.1
    assert plane.inliers[:400].mean() > 0.97 and plane.inliers[400:].mean() < 0.05
    # the fit's standard deviation matches the noise: 1 cm on 400 points spread over 15 m
    assert 0.0005 < np.sqrt(plane.var_height) / unit < 0.005


def test_fit_without_road_points_fails():
    X = np.column_stack([np.zeros(50), -np.ones(50), np.linspace(5, 20, 50)])  # above the camera
    plane = fit_road_plane(X, None, RoadConfig())
    assert not plane.ok and plane.status == "too_few_points"


def test_occluded_road_a_box_filling_the_lower_image():
    cfg = RoadConfig(pitch_rad=0.0)
    n = normal_from_pitch(0.0)
    depth = plane_depth(n)
    region = road_region(INTR, cfg)
    X, uv = points_from_depth(depth, INTR, region)
    clear = fit_road_plane(X, n, cfg, cells=region.cells_of(uv), n_cells=region.n_cells)
    assert clear.ok and clear.height == pytest.approx(H_CAM, rel=1e-3) and clear.coverage == 1.0
    # a van's back 4 m ahead fills the image below row 52 and most of the road region
    box = depth.copy()
    box[52:, 40:280] = 4.0
    X, uv = points_from_depth(box, INTR, region)
    occ = fit_road_plane(X, n, cfg, cells=region.cells_of(uv), n_cells=region.n_cells)
    assert not occ.ok and occ.status == "occluded"
    tr = RoadTracker(cfg, track_height=True)
    assert tr.step(X, None, region.cells_of(uv), region.n_cells).status == "occluded"


def test_crest_is_not_planar_and_flat_road_is():
    rng = np.random.default_rng(5)
    n = normal_from_pitch(0.0)
    cfg = RoadConfig(pitch_rad=0.0)
    road = road_points(rng, 600, n, noise=0.005)
    assert fit_road_plane(road, n, cfg).ok
    # a crest 9 m ahead: beyond it the road falls away by 3 degrees (y grows: down)
    crest = road.copy()
    beyond = crest[:, 2] > 9.0
    crest[beyond, 1] += np.tan(np.radians(3.0)) * (crest[beyond, 2] - 9.0)
    plane = fit_road_plane(crest, n, cfg)
    assert not plane.ok and plane.status == "not_planar" and plane.bend_deg > cfg.max_bend_deg


def test_tracker_ignores_one_bad_frame_and_relocks_on_a_lasting_change():
    rng = np.random.default_rng(7)
    cfg = RoadConfig(pitch_rad=-0.03)
    n_true = normal_from_pitch(-0.02)
    tr = RoadTracker(cfg)
    for _ in range(6):
        rs = tr.step(road_points(rng, 300, n_true) * 0.5)
        assert rs.ok and rs.scale == pytest.approx(2.0, rel=0.01)
    assert angle_deg(tr.normal, n_true) < 0.1
    before = tr.normal.copy()
    # one frame with a plane tilted by 2.5 degrees (a bump, a car body's pitch under braking)
    bad = tr.step(road_points(rng, 300, normal_from_pitch(-0.02 + np.radians(2.5))) * 0.5)
    assert not bad.ok and bad.status == "normal_jump"
    np.testing.assert_allclose(tr.normal, before)
    rs = tr.step(road_points(rng, 300, n_true) * 0.5)
    assert rs.ok and rs.scale == pytest.approx(2.0, rel=0.01)
    # a lasting pitch change (the camera re-mounted): accepted after relock_frames fits
    n_new = normal_from_pitch(-0.02 + np.radians(2.0))
    st = [tr.step(road_points(rng, 300, n_new)).status for _ in range(cfg.relock_frames + 1)]
    assert st[: cfg.relock_frames - 1] == ["normal_jump"] * (cfg.relock_frames - 1)
    assert st[-1] == "ok" and abs(tr.pitch - pitch_of(n_new)) < np.radians(0.2)


def test_tracker_height_jump_in_a_steady_unit():
    rng = np.random.default_rng(8)
    n = normal_from_pitch(0.0)
    tr = RoadTracker(RoadConfig(pitch_rad=0.0), track_height=True)
    for _ in range(4):
        assert tr.step(road_points(rng, 300, n) * 1.2).ok
    bad = tr.step(road_points(rng, 300, n) * 1.6)     # one depth map 33 % long
    assert bad.status == "height_jump" and not bad.ok
    good = tr.step(road_points(rng, 300, n) * 1.2)
    assert good.ok and good.scale == pytest.approx(1 / 1.2, rel=0.01)


def test_tracked_normal_keeps_a_noisy_tilt_out_of_the_height():
    """Noisy points (triangulation-like, 8 cm) tilt each pair's free fit; the height along the
    tracked normal spreads less over the pairs than the free plane's height."""
    rng = np.random.default_rng(9)
    n = normal_from_pitch(0.0)
    cfg = RoadConfig(pitch_rad=0.0, inlier_rel=0.15, min_inlier_fraction=0.1)
    tr = RoadTracker(cfg)
    tracked, free = [], []
    for _ in range(40):
        P = road_points(rng, 80, n, noise=0.08)
        free.append(fit_road_plane(P, tr.normal, cfg).height)
        rs = tr.step(P)
        if rs.ok:
            tracked.append(rs.height)
    assert len(tracked) >= 30
    assert np.std(tracked[10:]) < 0.7 * np.std(free[10:])
    assert np.median(tracked) == pytest.approx(H_CAM, rel=0.01)


def test_two_view_points_give_the_metric_translation_length():
    rng = np.random.default_rng(11)
    n = normal_from_pitch(-0.01)
    road = road_points(rng, 500, n, noise=0.0, z=(5.0, 20.0), half_width=3.0)
    R = so3_exp(np.array([0.001, 0.01, -0.002]))       # X_1 = R X_0 + t
    t_metric = np.array([0.05, -0.02, 1.1])
    uv0, z0 = project(road, INTR)
    uv1, z1 = project(road @ R.T + t_metric, INTR)
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    X, uv, w = points_from_two_view(uv0, uv1, R, t_metric / np.linalg.norm(t_metric), INTR, region)
    assert len(X) > 200 and np.all(region.cells_of(uv) >= 0)
    rs = RoadTracker(cfg).step(X, w, region.cells_of(uv), region.n_cells)
    assert rs.ok and rs.scale == pytest.approx(np.linalg.norm(t_metric), rel=1e-3)


def test_dense_road_matches_use_only_the_region_and_the_fb_check():
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    flow = np.zeros((96, 320, 2), np.float32)
    flow[..., 1] = 2.0
    bw = -flow.copy()
    bw[60:, :160] = 0.0                     # the backward flow disagrees on the lower left
    c = dense_road_matches(flow, region, flow_bw=bw, stride=2)
    assert len(c) > 100
    assert np.all(region.mask[c.uv_k[:, 1].astype(int), c.uv_k[:, 0].astype(int)])
    assert not np.any((c.uv_k[:, 1] >= 62) & (c.uv_k[:, 0] < 158))
    np.testing.assert_allclose(c.uv_k1 - c.uv_k, np.tile([0.0, 2.0], (len(c), 1)))


def test_road_region_lies_below_the_horizon():
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    rows = np.nonzero(region.mask.any(axis=1))[0]
    # the horizon of a level camera is row cy = 47; z < 12 h starts f / 12 = 15 rows below it
    assert rows.min() >= 47 + 183.0 / cfg.depth_ratio - 1 and rows.max() == 95
    assert region.n_cells >= 12 and region.cell[~region.mask].max() == -1


@pytest.mark.parametrize("key,value", [("camera_height_m", 0.0), ("inlier_rel", 0.5),
                                       ("height_from", "mean"), ("tracker_gain", 0.0),
                                       ("depth_ratio", 1.0), ("normal_from", "stereo"),
                                       ("normal_meas_cov_scale", 0.5), ("normal_gate_chi2", 0.0)])
def test_bad_settings_are_refused(key, value):
    with pytest.raises(ValueError, match=key):
        check_config(RoadConfig(**{key: value}))
    with pytest.raises(ValueError, match=key):
        RoadTracker(RoadConfig(**{key: value}))


def _texture(a, b):
    """Smooth value noise on plane coordinates (metres), fixed seed."""
    from scipy.ndimage import map_coordinates

    rng = np.random.default_rng(0)
    out = np.zeros_like(a)
    for cell, amp in ((0.12, 0.5), (0.4, 0.3), (1.5, 0.2)):
        grid = rng.random((256, 256))
        out += amp * map_coordinates(grid, [a / cell, b / cell], order=1, mode="grid-wrap")
    return out


def render_road(T_world_cam, n_world=np.array([0.0, 1.0, 0.0]), h=H_CAM, box_z=None, ss=2):
    """(H, W) uint8 view of a textured road n . X = h (world = camera 0) and, with box_z, a
    textured wall z = box_z (a van's back) across the lower image."""
    w, hh = INTR.width, INTR.height
    off = (np.arange(ss) + 0.5) / ss - 0.5
    U, V = np.meshgrid((np.arange(w)[:, None] + off).ravel(), (np.arange(hh)[:, None] + off).ravel())
    rays = np.stack([(U - INTR.cx) / INTR.fx, (V - INTR.cy) / INTR.fy, np.ones_like(U)], -1)
    d = rays @ T_world_cam[:3, :3].T
    c = T_world_cam[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (h - c @ n_world) / (d @ n_world)
    lam = np.where(lam > 0, lam, np.inf)
    P = c + d * np.where(np.isfinite(lam), lam, 0.0)[..., None]
    val = np.where(np.isfinite(lam), _texture(P[..., 0] + 50.0, P[..., 2] + 50.0), 0.3)
    if box_z is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            lb = (box_z - c[2]) / d[..., 2]
        Pb = c + d * lb[..., None]
        hit = (lb > 0) & (lb < lam) & (np.abs(Pb[..., 0]) < 1.2) & (Pb[..., 1] > -0.5)
        val = np.where(hit, _texture(Pb[..., 0] + 90.0, Pb[..., 1] + 90.0), val)
    val = val.reshape(hh, ss, w, ss).mean(axis=(1, 3))
    return np.clip(30 + 200 * val, 0, 255).astype(np.uint8)


def _pose(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@pytest.mark.parametrize("step", [0.4, 1.0])
def test_homography_recovers_the_metric_step(step):
    pitch = -0.02
    n = normal_from_pitch(pitch)
    # camera 0 pitched: its world road normal is n (camera frame of frame 0 = world)
    T0 = np.eye(4)
    R_rel = so3_exp(np.array([0.0, 0.01, 0.0]))          # turning slightly
    T1 = _pose(R_rel, np.array([0.02, 0.0, step]))          # camera 1 in camera 0
    img0 = render_road(T0, n)
    img1 = render_road(T1, n)
    R = R_rel.T                                             # X_1 = R X_0 + t
    t = -R_rel.T @ T1[:3, 3]
    cfg = RoadConfig(pitch_rad=pitch)
    region = road_region(INTR, cfg)
    plane = fit_road_homography(img0, img1, R, t / np.linalg.norm(t), INTR, region, n, cfg)
    assert plane.ok, plane.status
    s = cfg.camera_height_m / plane.height
    assert s == pytest.approx(np.linalg.norm(t), rel=0.01)
    rs = RoadTracker(cfg).update(plane, gate_normal=False)
    assert rs.ok and rs.scale == pytest.approx(np.linalg.norm(t), rel=0.01)
    assert rs.rel_std >= cfg.min_rel_std - 1e-9


def test_homography_flags_a_van_filling_the_lower_image():
    n = normal_from_pitch(0.0)
    T1 = _pose(np.eye(3), np.array([0.0, 0.0, 0.8]))
    img0 = render_road(np.eye(4), n, box_z=5.0)
    img1 = render_road(T1, n, box_z=5.8)        # the van drives as fast: it stays 5 m ahead
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    clear = fit_road_homography(render_road(np.eye(4), n), render_road(T1, n), np.eye(3),
                                np.array([0.0, 0.0, -1.0]), INTR, region, n, cfg)
    assert clear.ok and cfg.camera_height_m / clear.height == pytest.approx(0.8, rel=0.01)
    plane = fit_road_homography(img0, img1, np.eye(3), np.array([0.0, 0.0, -1.0]), INTR, region, n, cfg)
    assert not plane.ok and plane.status in ("occluded", "not_planar", "ambiguous")


def test_road_stream_gives_both_cues_of_a_pair():
    from hybrid_vo.geometry.road import RoadStream, essential_motion

    n = normal_from_pitch(0.0)
    T1 = _pose(so3_exp(np.array([0.0, 0.005, 0.0])), np.array([0.0, 0.0, 0.9]))
    img0, img1 = render_road(np.eye(4), n), render_road(T1, n)
    R, t = essential_motion(T1)
    np.testing.assert_allclose(np.linalg.norm(t), 1.0)
    # camera 1 centre (T1[:3, 3] in camera 0) is the origin of camera 1: R c + |c| t = 0
    np.testing.assert_allclose(R @ T1[:3, 3] + np.linalg.norm(T1[:3, 3]) * t, 0.0, atol=1e-12)
    stream = RoadStream(INTR, RoadConfig(pitch_rad=0.0))
    depth = plane_depth(n) * 1.3                        # learned depth 30 % long
    rt, rd = stream.pair(img0, img1, depth, T1)
    assert rd.ok and rd.scale == pytest.approx(1 / 1.3, rel=0.005)
    assert rt.ok and rt.scale == pytest.approx(0.9, rel=0.01)
    rt, rd = stream.pair(img0, img1, None, None)
    assert rt is None and rd is None
    with pytest.raises(ValueError, match="translation"):
        essential_motion(np.eye(4))


def test_two_view_tracker_gates_a_step_that_leaves_the_speed():
    from hybrid_vo.geometry.road import RoadPlane, two_view_tracker

    cfg = RoadConfig(pitch_rad=0.0)
    tr = two_view_tracker(cfg)
    n = normal_from_pitch(0.0)

    def plane(step):   # a homography plane in units of |t| = 1: height = camera height / step
        return RoadPlane(n, H_CAM / step, 1e-6, np.ones(100, bool), 100, np.nan, 1.0, 0.0, True, "ok")

    for step in (1.0, 1.01, 1.02, 1.02):
        assert tr.update(plane(step), gate_normal=False).ok
    bad = tr.update(plane(1.4), gate_normal=False)            # 40 % longer than the speed
    assert not bad.ok and bad.status == "height_jump"
    good = tr.update(plane(1.03), gate_normal=False)
    assert good.ok and good.scale == pytest.approx(1.03)


def test_normal_filter_averages_noisy_fits_and_gates_an_outlier():
    from hybrid_vo.geometry.road import RoadNormalFilter, _basis

    cfg = RoadConfig(pitch_rad=0.0, normal_process_std_deg=0.0)
    f = RoadNormalFilter(cfg)
    n_true = normal_from_pitch(np.radians(-1.5), np.radians(0.5))
    rng = np.random.default_rng(3)
    sigma, size = np.radians(1.0), 0.5               # each fit's tilt std; |m| = s / h
    B = _basis(n_true)[[0, 2]]
    cov_m = (sigma * size) ** 2 * (B.T @ B) + 1e-6 * np.outer(n_true, n_true)
    p0 = np.trace(f.cov)
    for _ in range(40):
        u = n_true + B.T @ rng.normal(0.0, sigma, 2)
        f.update(size * u / np.linalg.norm(u), cov_m)
    assert f.n_updates >= 37                          # a 99 % gate: the odd fit of 40 gated
    counts = (f.n_updates, f.n_rejected)
    assert angle_deg(f.normal, n_true) < 0.5
    assert np.trace(f.cov) < 0.1 * p0
    before = f.normal.copy()
    tilted = normal_from_pitch(np.radians(-12.0))     # a wall or a car's back: gated out
    assert not f.update(size * tilted, cov_m)
    assert not f.update(np.array([np.nan, 0.5, 0.0]), cov_m)
    np.testing.assert_array_equal(f.normal, before)
    assert (f.n_updates, f.n_rejected) == (counts[0], counts[1] + 2)
    c = f.cov.copy()
    RoadNormalFilter.predict(f)                        # no random walk configured
    np.testing.assert_allclose(f.cov, c)
    f.cfg = RoadConfig(pitch_rad=0.0, normal_process_std_deg=0.5)
    f.predict()
    np.testing.assert_allclose(f.cov - c, np.eye(2) * np.radians(0.5) ** 2)


def test_homography_normal_filter_finds_a_pitch_the_prior_misses():
    """The camera pitched 1.5 deg nose down against the road, the prior level: along the prior
    normal the homography misreads the step by several per cent; the filter of its own
    free-normal fits finds the pitch over a few pairs and the step with it."""
    from hybrid_vo.geometry.road import RoadNormalFilter, _basis

    n = normal_from_pitch(np.radians(-1.5))               # road normal in camera 0 (= world)
    fwd = _basis(n)[2]                                    # along the road
    step = 0.9
    frames = [render_road(_pose(np.eye(3), k * step * fwd), n) for k in range(7)]
    R, t = np.eye(3), -fwd                                # X_1 = X_0 - step fwd
    cfg = RoadConfig(pitch_rad=0.0)
    region = road_region(INTR, cfg)
    prior = fit_road_homography(frames[0], frames[1], R, t, INTR, region, None, cfg)
    assert prior.ok
    prior_err = abs(cfg.camera_height_m / prior.height / step - 1)
    assert prior_err > 0.04
    f = RoadNormalFilter(cfg)
    for k in range(6):
        f.predict()
        plane = fit_road_homography(frames[k], frames[k + 1], R, t, INTR, region, None, cfg, normal_filter=f)
        assert plane.ok, plane.status
    assert abs(np.degrees(f.pitch) + 1.5) < 0.4
    assert abs(cfg.camera_height_m / plane.height / step - 1) < 0.4 * prior_err
    assert f.n_updates == 6


def test_road_state_round_trips_and_refuses_another_normal_source():
    import json

    from hybrid_vo.errors import InputError
    from hybrid_vo.geometry.road import RoadStream
    from hybrid_vo.odometry.road_stream import restore_road, road_state

    a = RoadStream(INTR, RoadConfig(pitch_rad=0.0, normal_from="homography"))
    a.normal_filter.update(0.5 * normal_from_pitch(np.radians(-0.8)), np.eye(3) * 1e-5)
    a.normal_filter.predict()
    st = json.loads(json.dumps(road_state(a)))             # what the checkpoint stores
    b = RoadStream(INTR, RoadConfig(pitch_rad=0.0, normal_from="homography"))
    restore_road(b, st)
    np.testing.assert_array_equal(b.normal_filter.normal, a.normal_filter.normal)
    np.testing.assert_array_equal(b.normal_filter.cov, a.normal_filter.cov)
    assert b.normal_filter.n_updates == 1
    with pytest.raises(InputError, match="normal_from"):
        restore_road(RoadStream(INTR, RoadConfig(pitch_rad=0.0)), st)


def test_rig_tilt_is_the_prior_until_the_frames_outweigh_it():
    from hybrid_vo.geometry.road import RoadStream

    cfg = RoadConfig(pitch_rad=-0.012, rig_gate_rad=0.01, rig_prior_frames=5, rig_window=20)
    s = RoadStream(INTR, cfg)
    assert s.rig_tilt() == (pytest.approx(-0.012), 0.0)
    level = plane_depth(normal_from_pitch(0.0, 0.004))   # the rig really stands level, rolled 0.23 deg
    for k in range(4):                                   # fewer frames than the prior's weight
        s.depth_cue(level)
        assert s.rig_tilt()[0] == pytest.approx(-0.012)
    for k in range(3):
        s.depth_cue(level)
    pitch, roll = s.rig_tilt()
    assert abs(pitch) < 1.5e-3 and roll == pytest.approx(0.004, abs=1e-3)
    assert len(s.rig_tilts) == 7
    for k in range(30):
        s.depth_cue(level)
    assert len(s.rig_tilts) == cfg.rig_window             # a bounded window


def test_rig_normal_carries_the_homography_where_the_road_ahead_leaves_it():
    """(normal_from "depth", where the rig gate acts.) The camera stands level on a level road
    (rig pitch 0), but its learned depth draws the
    road ahead pitched 0.03 rad nose down (KITTI 09: the road 6-20 m ahead drops away). Along
    that tracked normal the homography reads the step about 14 % short; with the rig gate it
    takes the rig's normal, level, and reads the step."""
    from hybrid_vo.geometry.road import RoadStream

    n = normal_from_pitch(0.0)
    step = 0.9
    T1 = _pose(np.eye(3), np.array([0.0, 0.0, step]))
    img0, img1 = render_road(np.eye(4), n), render_road(T1, n)
    bent = plane_depth(normal_from_pitch(-0.03))
    reads = {}
    for gate in (0.0, 0.01):
        s = RoadStream(INTR, RoadConfig(pitch_rad=0.0, rig_gate_rad=gate, normal_from="depth"))
        rt, rd = s.pair(img0, img1, bent, T1)
        assert rd.ok and pitch_of(s.depth_tracker.normal) == pytest.approx(-0.03, abs=2e-3)
        assert rt.ok, rt.status
        reads[gate] = rt.scale / step
        assert s.rig_used == (gate > 0)
    assert 0.8 < reads[0.0] < 0.92
    assert reads[0.01] == pytest.approx(1.0, abs=0.01)
    # within the gate the tracked normal is kept (suspension pitch, a uniform slope)
    s = RoadStream(INTR, RoadConfig(pitch_rad=0.0, rig_gate_rad=0.01, normal_from="depth"))
    s.pair(img0, img1, plane_depth(normal_from_pitch(-0.005)), T1)
    assert not s.rig_used
    # a fixed prior normal, or the homography's own normal filter, takes no rig normal
    for mode in ("prior", "homography"):
        s = RoadStream(INTR, RoadConfig(pitch_rad=0.0, rig_gate_rad=0.01, normal_from=mode))
        s.pair(img0, img1, bent, T1)
        assert s._ahead_leaves_rig() and not s.rig_used
    # and a pair without a motion leaves no stale flag
    s = RoadStream(INTR, RoadConfig(pitch_rad=0.0, rig_gate_rad=0.01, normal_from="depth"))
    s.pair(img0, img1, bent, T1)
    assert s.rig_used
    s.pair(img0, img1, bent, None)
    assert not s.rig_used


@pytest.mark.parametrize("pitch, roll", [(-0.012, 0.0), (0.1, 0.1), (0.2, -0.25)])
def test_tilt_of_inverts_normal_from_pitch(pitch, roll):
    from hybrid_vo.geometry.road import tilt_of

    assert tilt_of(normal_from_pitch(pitch, roll)) == (pytest.approx(pitch, abs=1e-12), pytest.approx(roll, abs=1e-12))


def test_road_state_round_trips_the_rig_tilts():
    import json

    from hybrid_vo.geometry.road import RoadStream
    from hybrid_vo.odometry.road_stream import restore_road, road_state

    cfg = RoadConfig(pitch_rad=-0.012, rig_gate_rad=0.01, rig_prior_frames=2)
    a = RoadStream(INTR, cfg)
    for p in (0.0, 0.002, -0.001):
        a.depth_cue(plane_depth(normal_from_pitch(p)))
    b = RoadStream(INTR, cfg)
    restore_road(b, json.loads(json.dumps(road_state(a))))
    assert b.rig_tilts == a.rig_tilts and len(b.rig_tilts) == 3
    assert b.rig_tilt() == a.rig_tilt()
