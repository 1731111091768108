"""level_revisits: one road height under every pass of a trajectory that drifts in height."""
from __future__ import annotations

import numpy as np

from hybrid_vo.synth.trajectory import level_revisits, revisit_gaps, revisit_pairs

RADIUS_M = 60.0


def two_laps(drift_m: float, slope: float = 0.0) -> np.ndarray:
    """(N,4,4) T_world_cam0: two laps of a circle of radius RADIUS_M at 1 m per frame, the
    camera looking along the path, sinking drift_m per lap (y down) on top of a hill of the
    given slope on one side; the first pose is the identity."""
    n = int(2 * 2 * np.pi * RADIUS_M)
    a = np.arange(n) / RADIUS_M
    x, z = RADIUS_M * (1 - np.cos(a)), RADIUS_M * np.sin(a)
    y = drift_m * a / (2 * np.pi) + slope * RADIUS_M * (1 - np.cos(a))  # the hill: the same at a place on both laps
    P = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        f = np.array([np.sin(a[k]), 0.0, np.cos(a[k])])
        d = np.array([0.0, 1.0, 0.0])
        r = np.cross(d, f)
        P[k, :3, :3] = np.stack([r, d, f], 1)
        P[k, :3, 3] = (x[k], y[k], z[k])
    return P


def pitch_to_path(P: np.ndarray) -> np.ndarray:
    """(N-2,) rad: the angle between each camera's forward axis and the path direction."""
    t = P[2:, :3, 3] - P[:-2, :3, 3]
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return np.arccos(np.clip(np.einsum("ij,ij->i", t, P[1:-1, :3, 2]), -1, 1))


def test_a_lap_that_sinks_2_m_is_levelled_to_one_road():
    P = two_laps(drift_m=2.0)
    pairs = revisit_pairs(P)
    assert len(pairs) > 100
    assert np.median(np.abs(revisit_gaps(P, pairs))) > 1.5
    L = level_revisits(P)
    assert np.abs(revisit_gaps(L, pairs)).max() < 0.1
    np.testing.assert_allclose(L[0], np.eye(4), atol=1e-9)
    # plan view untouched; the camera keeps its attitude to its (re-sloped) path: the drifting
    # path sinks 0.3 deg below the level cameras, the levelled one keeps that angle
    np.testing.assert_allclose(L[:, [0, 2], 3], P[:, [0, 2], 3])
    before, after = pitch_to_path(P)[5:-5], pitch_to_path(L)[5:-5]
    assert np.median(before) > np.radians(0.25)
    assert np.abs(after - before).max() < np.radians(0.1)  # the kinks of c at its knots, smoothed


def test_a_trajectory_whose_passes_agree_is_unchanged():
    P = two_laps(drift_m=0.0, slope=0.03)  # a hill, at the same height on both laps
    pairs = revisit_pairs(P)
    assert np.abs(revisit_gaps(P, pairs)).max() < 0.05  # the slope along j's heading is accounted for
    assert level_revisits(P) is not P
    np.testing.assert_array_equal(level_revisits(P), P)


def test_a_straight_drive_has_no_revisits():
    P = np.tile(np.eye(4), (300, 1, 1))
    P[:, 2, 3] = np.arange(300.0)
    assert len(revisit_pairs(P)) == 0
    np.testing.assert_array_equal(level_revisits(P), P)


def test_rig_pitch_is_the_cameras_angle_to_its_path():
    from hybrid_vo.geometry.se3 import rot_x
    from hybrid_vo.synth.trajectory import drive, rig_pitch

    assert abs(rig_pitch(drive("05", 0))) < 1e-3  # a generated camera follows the road's slope
    P = two_laps(drift_m=0.0, slope=0.03)
    # level cameras over a hill that climbs and falls alike: the path tilts under them both
    # ways, and the median cancels
    assert abs(rig_pitch(P)) < 2e-3
    down = P.copy()
    down[:, :3, :3] = P[:, :3, :3] @ rot_x(-0.0175)  # KITTI's rig: looking 1 deg down
    assert abs(rig_pitch(down) - rig_pitch(P) + 0.0175) < 2e-4


def test_a_world_along_a_given_trajectory_reads_its_rig_pitch(tmp_path):
    from hybrid_vo.datasets.kitti import KittiOdometry
    from hybrid_vo.geometry.se3 import rot_x
    from hybrid_vo.synth.export import export_sequence

    P = np.tile(np.eye(4), (200, 1, 1))
    P[:, 2, 3] = np.arange(200.0)
    P[:, :3, :3] = rot_x(-0.02)  # nose down 0.02 rad (VISO2 sign), the path level
    P = np.linalg.inv(P[0]) @ P
    out = export_sequence("00", tmp_path / "given", size=(64, 32), trajectory=P, n_frames=3, progress=False)
    seq = KittiOdometry(out, "00", size=(64, 32), source="synthetic")
    assert abs(seq.rig_pitch_rad + 0.02) < 1e-4
    gen = export_sequence("05", tmp_path / "gen", size=(64, 32), n_frames=3, progress=False, trajectory="generated")
    assert KittiOdometry(gen, "05", size=(64, 32), source="synthetic").rig_pitch_rad == 0.0
    assert KittiOdometry(gen, "05", size=(64, 32), source="kitti").rig_pitch_rad is None
