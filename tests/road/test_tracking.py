"""The road trackers (hybrid_vo.road.tracking): gates, re-locks, the normal filter."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.road import RoadConfig, RoadTracker, angle_deg, fit_road_plane, normal_from_pitch, pitch_of
from road_scenes import H_CAM, road_points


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


def test_two_view_tracker_gates_a_step_that_leaves_the_speed():
    from hybrid_vo.road import RoadPlane, two_view_tracker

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
    from hybrid_vo.road import RoadNormalFilter, tangent_basis

    cfg = RoadConfig(pitch_rad=0.0, normal_process_std_deg=0.0)
    f = RoadNormalFilter(cfg)
    n_true = normal_from_pitch(np.radians(-1.5), np.radians(0.5))
    rng = np.random.default_rng(3)
    sigma, size = np.radians(1.0), 0.5               # each fit's tilt std; |m| = s / h
    B = tangent_basis(n_true)[[0, 2]]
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
