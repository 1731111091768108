"""Both road cues of a sequence (hybrid_vo.road.stream): the pair, the rig's pitch, the state."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.geometry.se3 import so3_exp
from hybrid_vo.road import RoadConfig, normal_from_pitch, pitch_of
from road_scenes import INTR, plane_depth, render_road, pose


def test_road_stream_gives_both_cues_of_a_pair():
    from hybrid_vo.road import RoadStream, essential_motion

    n = normal_from_pitch(0.0)
    T1 = pose(so3_exp(np.array([0.0, 0.005, 0.0])), np.array([0.0, 0.0, 0.9]))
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


def test_road_state_round_trips_and_refuses_another_normal_source():
    import json

    from hybrid_vo.errors import InputError
    from hybrid_vo.road import RoadStream
    
    a = RoadStream(INTR, RoadConfig(pitch_rad=0.0, normal_from="homography"))
    a.normal_filter.update(0.5 * normal_from_pitch(np.radians(-0.8)), np.eye(3) * 1e-5)
    a.normal_filter.predict()
    st = json.loads(json.dumps(a.state_dict()))             # what the checkpoint stores
    b = RoadStream(INTR, RoadConfig(pitch_rad=0.0, normal_from="homography"))
    b.load_state_dict(st)
    np.testing.assert_array_equal(b.normal_filter.normal, a.normal_filter.normal)
    np.testing.assert_array_equal(b.normal_filter.cov, a.normal_filter.cov)
    assert b.normal_filter.n_updates == 1
    with pytest.raises(InputError, match="normal_from"):
        RoadStream(INTR, RoadConfig(pitch_rad=0.0)).load_state_dict(st)


def test_rig_tilt_is_the_prior_until_the_frames_outweigh_it():
    from hybrid_vo.road import RoadStream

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
    from hybrid_vo.road import RoadStream

    n = normal_from_pitch(0.0)
    step = 0.9
    T1 = pose(np.eye(3), np.array([0.0, 0.0, step]))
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


def test_road_state_round_trips_the_rig_tilts():
    import json

    from hybrid_vo.road import RoadStream
    
    cfg = RoadConfig(pitch_rad=-0.012, rig_gate_rad=0.01, rig_prior_frames=2)
    a = RoadStream(INTR, cfg)
    for p in (0.0, 0.002, -0.001):
        a.depth_cue(plane_depth(normal_from_pitch(p)))
    b = RoadStream(INTR, cfg)
    b.load_state_dict(json.loads(json.dumps(a.state_dict())))
    assert b.rig_tilts == a.rig_tilts and len(b.rig_tilts) == 3
    assert b.rig_tilt() == a.rig_tilt()
