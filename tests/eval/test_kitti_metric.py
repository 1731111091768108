"""KITTI odometry metric: hand-derivable cases, devkit float quirks, real ground truth."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.eval.kitti_metric import (LENGTHS, devkit_inv, devkit_matmul, evaluate_sequences,
                                         kitti_odometry_errors, rotation_error, trajectory_distances)
from hybrid_vo.geometry.se3 import accumulate, make_pose, relative_poses, rot_y, so3_exp


def straight(n, step):
    """Driving along z at ``step`` metres per frame."""
    return np.stack([make_pose(np.eye(3), [0.0, 0.0, step * k]) for k in range(n)])


def scaled(poses, s):
    out = poses.copy()
    out[:, :3, 3] *= s
    return out


def reference_errors(gt, est):
    """Plain float64 version of the devkit loop (independent of the float32 emulation)."""
    d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1))])
    t, r = [], []
    for f in range(0, len(gt), 10):
        for L in LENGTHS:
            idx = np.nonzero(d > d[f] + L)[0]
            if not len(idx):
                continue
            last = idx[0]
            E = np.linalg.inv(np.linalg.inv(est[f]) @ est[last]) @ (np.linalg.inv(gt[f]) @ gt[last])
            r.append(np.arccos(np.clip(0.5 * (np.trace(E[:3, :3]) - 1), -1, 1)) / L)
            t.append(np.linalg.norm(E[:3, 3]) / L)
    return len(t), np.mean(t) * 100, np.mean(r) * 180 / np.pi * 100


def test_pure_scale_error_gives_its_percentage():
    step = 0.125  # exact in binary, so the float32 path lengths are exact too
    gt = straight(4000, step)  # 500 m at 1.25 m/s
    e = kitti_odometry_errors(gt, scaled(gt, 1.02))
    # each segment ends at the first frame past L: |t_d| = L + step, error 2% of it
    firsts = np.arange(0, 4000, 10)
    expect_t, n = [], 0
    for L in LENGTHS:
        ok = firsts + round(L / step) + 1 <= 3999
        n += ok.sum()
        expect_t += [0.02 * (L + step) / L] * int(ok.sum())
    assert e.segments == n
    assert e.t_rel == pytest.approx(100 * np.mean(expect_t), rel=1e-5)
    assert f"{e.t_rel:.2f}" == "2.00"
    assert e.r_rel == 0.0
    assert set(e.length.tolist()) == {100.0, 200.0, 300.0, 400.0}


def test_constant_yaw_drift_gives_known_r_rel():
    omega, step = 2e-4, 1.0  # rad per frame, metres per frame
    gt = straight(1000, step)
    rel = relative_poses(gt)
    est = accumulate(np.stack([make_pose(rot_y(omega), T[:3, 3]) for T in rel]))
    e = kitti_odometry_errors(gt, est)
    # a segment of length L spans m = L / step + 1 frames, so its residual yaw is m * omega
    m = e.last_frame - e.first_frame
    assert np.all(m == (e.length / step + 1).astype(int))
    expect = np.mean(m * omega / e.length) * 180 / np.pi * 100
    assert e.r_rel == pytest.approx(expect, rel=2e-3)
    assert e.r_rel == pytest.approx(omega * 180 / np.pi * 100, rel=1e-2)  # ~1.146 deg/100 m


def test_short_run_has_no_segments():
    gt = straight(90, 1.0)
    e = kitti_odometry_errors(gt, scaled(gt, 1.1))
    assert e.segments == 0 and e.t_rel is None and e.r_rel is None
    assert e.by_length() == [] and e.by_speed() == []
    # exactly 100 m is not enough: the devkit needs a frame *beyond* dist[first] + 100
    assert kitti_odometry_errors(straight(101, 1.0), straight(101, 1.0)).segments == 0
    assert kitti_odometry_errors(straight(102, 1.0), straight(102, 1.0)).segments == 1


def test_devkit_float_quirks():
    # the trace is summed in float32: a 1e-4 rad residual rounds to zero, 1e-3 does not
    assert rotation_error(make_pose(rot_y(1e-4), np.zeros(3))) == 0.0
    assert rotation_error(make_pose(rot_y(1e-3), np.zeros(3))) == pytest.approx(1e-3, rel=0.2)
    d = trajectory_distances(straight(3, 0.1))
    assert d.dtype == np.float32 and d[2] == np.float32(np.float32(0.1) + np.float32(0.1))


def test_devkit_linear_algebra_matches_numpy():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(50, 4, 4)) + 3 * np.eye(4)
    np.testing.assert_allclose(devkit_inv(M), np.linalg.inv(M), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(devkit_matmul(M, M[::-1]), M @ M[::-1], rtol=1e-12)
    T = np.stack([make_pose(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 100) for _ in range(10)])
    np.testing.assert_allclose(devkit_inv(T) @ T, np.tile(np.eye(4), (10, 1, 1)), atol=1e-12)


def test_bins_by_length_and_speed():
    gt = straight(5000, 0.1)
    e = kitti_odometry_errors(gt, scaled(gt, 1.03))
    lengths = [b[0] for b in e.by_length()]
    assert lengths == [100.0, 200.0, 300.0, 400.0]
    assert all(b[1] == pytest.approx(3.0, rel=2e-3) for b in e.by_length())
    speeds = e.by_speed()  # every segment drives at ~1 m/s: only the 2 m/s bin (|v - 2| < 2)
    assert [b[0] for b in speeds] == [2.0] and speeds[0][3] == e.segments
    assert np.allclose(e.speed, 1.0, rtol=2e-3)


def test_several_sequences_pooled_and_mean():
    a, b = straight(3000, 0.1), straight(6000, 0.1)
    res = evaluate_sequences({"a": (a, scaled(a, 1.02)), "b": (b, scaled(b, 1.04)), "c": (a[:50], a[:50])})
    ea, eb = res.per_sequence["a"], res.per_sequence["b"]
    assert res.per_sequence["c"].segments == 0
    assert res.pooled.segments == ea.segments + eb.segments
    assert res.t_rel_mean == pytest.approx((ea.t_rel + eb.t_rel) / 2)
    pooled = (ea.t_rel * ea.segments + eb.t_rel * eb.segments) / (ea.segments + eb.segments)
    assert res.pooled.t_rel == pytest.approx(pooled, rel=1e-5)
    assert res.pooled.t_rel > res.t_rel_mean  # b has more (and worse) segments
    assert res.to_dict()["mean_of_sequences"]["t_rel"] == res.t_rel_mean


def test_bad_input():
    with pytest.raises(InputError, match="estimate has 9 poses but the ground truth has 10"):
        kitti_odometry_errors(straight(10, 1.0), straight(9, 1.0))
    bad = straight(10, 1.0)
    bad[3, 0, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        kitti_odometry_errors(straight(10, 1.0), bad)
    with pytest.raises(InputError, match="shape"):
        kitti_odometry_errors(np.zeros((10, 4)), np.zeros((10, 4)))


def test_real_ground_truth_perturbed(kitti_root):
    from hybrid_vo.io.poses import read_kitti_poses

    gt = read_kitti_poses(kitti_root / "poses" / "04.txt")  # 271 frames, ~394 m
    e = kitti_odometry_errors(gt, scaled(gt, 1.02))
    assert e.segments > 0 and 1.9 < e.t_rel < 2.1 and e.r_rel < 1e-3
    rng = np.random.default_rng(1)
    rel = relative_poses(gt)
    est = accumulate(np.stack([T @ make_pose(so3_exp(rng.normal(0, 2e-3, 3)), rng.normal(0, 0.02, 3))
                               for T in rel]))
    e = kitti_odometry_errors(gt, est)
    n, t_ref, r_ref = reference_errors(gt, est)
    assert e.segments == n
    assert e.t_rel == pytest.approx(t_ref, rel=1e-4) and e.r_rel == pytest.approx(r_ref, rel=1e-3)
    same = kitti_odometry_errors(gt, gt)
    assert same.t_rel < 1e-10 and same.r_rel == 0.0


def devkit_loop(gt, est):
    """Line-by-line transliteration of the devkit's calcSequenceErrors with numpy float32
    scalars (float) and float64 (double), independent of the vectorised implementation."""
    f32 = np.float32
    dist = [f32(0.0)]
    for i in range(1, len(gt)):
        dx = f32(gt[i - 1][0, 3] - gt[i][0, 3])
        dy = f32(gt[i - 1][1, 3] - gt[i][1, 3])
        dz = f32(gt[i - 1][2, 3] - gt[i][2, 3])
        dist.append(f32(dist[i - 1] + np.sqrt(f32(f32(dx * dx) + f32(dy * dy)) + f32(dz * dz))))
    out = []
    for first in range(0, len(gt), 10):
        for L in LENGTHS:
            L = f32(L)
            last = next((i for i in range(first, len(dist)) if dist[i] > f32(dist[first] + L)), -1)
            if last == -1:
                continue
            E = devkit_matmul(devkit_inv(devkit_matmul(devkit_inv(est[first]), est[last])),
                              devkit_matmul(devkit_inv(gt[first]), gt[last]))
            a, b, c = f32(E[0, 0]), f32(E[1, 1]), f32(E[2, 2])
            d = f32(0.5 * (np.float64(f32(f32(a + b) + c)) - 1.0))
            r = f32(np.arccos(np.float64(max(min(d, f32(1.0)), f32(-1.0)))))
            tx, ty, tz = f32(E[0, 3]), f32(E[1, 3]), f32(E[2, 3])
            t = np.sqrt(f32(f32(tx * tx) + f32(ty * ty)) + f32(tz * tz))
            speed = f32(np.float64(L) / (0.1 * np.float64(f32(last - first + 1))))
            out.append((first, last, float(L), f32(r / L), f32(t / L), speed))
    return out


def test_vectorised_matches_devkit_transliteration(kitti_root):
    from hybrid_vo.io.poses import read_kitti_poses

    gt = read_kitti_poses(kitti_root / "poses" / "04.txt")
    rng = np.random.default_rng(7)
    rel = relative_poses(gt)
    est = accumulate(np.stack([T @ make_pose(so3_exp(rng.normal(0, 1e-3, 3)), rng.normal(0, 0.03, 3))
                               for T in rel]))
    e = kitti_odometry_errors(gt, est)
    ref = devkit_loop(gt, est)
    assert e.segments == len(ref) > 0
    got = list(zip(e.first_frame, e.last_frame, e.length.astype(float), e.r_err, e.t_err, e.speed))
    for g, r in zip(got, ref):
        assert g[:3] == r[:3]
        assert g[3] == r[3] and g[4] == r[4] and g[5] == r[5]  # bit for bit
    t = np.float32(0)
    for r in ref:
        t = np.float32(t + r[4])
    assert e.t_rel == pytest.approx(float(np.float32(t / np.float32(len(ref)))) * 100, rel=1e-7)


def _curving_drive(n=400, yaw_rate=0.004):
    """A 400 m curving drive, 1 m a frame."""
    from hybrid_vo.geometry.se3 import pose_from_xyz_euler

    step = pose_from_xyz_euler(np.array([0.0, 0.0, 1.0]), np.array([0.0, yaw_rate, 0.0]))
    return accumulate(np.repeat(step[None], n - 1, 0))


def test_length_heading_split_a_short_scale_is_length_a_yaw_bias_is_heading():
    from hybrid_vo.eval.kitti_metric import length_heading_split

    gt = _curving_drive()
    short = relative_poses(gt)
    short[:, :3, 3] *= 0.9
    r = length_heading_split(gt, accumulate(short))
    assert r["length_ratio"] == pytest.approx(0.9)
    assert r["t_rel"] == pytest.approx(10.0, abs=0.5)
    assert r["t_rel_true_lengths"] < 1e-6 and r["t_rel_one_scale"] < 1e-6
    assert r["t_rel_true_rotations"] == pytest.approx(r["t_rel"], abs=0.5)   # the steps stay short
    turned = relative_poses(gt) @ make_pose(rot_y(0.002), np.zeros(3))      # a yaw bias per step
    r = length_heading_split(gt, accumulate(turned))
    assert r["length_ratio"] == pytest.approx(1.0) and r["t_rel"] > 3.0
    assert r["t_rel_true_rotations"] < 1e-6
    assert r["t_rel_true_lengths"] == pytest.approx(r["t_rel"], rel=1e-6)
    with pytest.raises(InputError, match="399 estimated poses"):
        length_heading_split(gt, gt[:-1])


def test_length_heading_split_measures_a_steady_pitch_drift():
    from hybrid_vo.eval.kitti_metric import length_heading_split

    gt = _curving_drive()
    bias = np.radians(0.01)                                                  # nose up every step
    pitched = relative_poses(gt) @ make_pose(so3_exp(np.array([bias, 0.0, 0.0])), np.zeros(3))
    r = length_heading_split(gt, accumulate(pitched))
    assert r["pitch_drift"] == pytest.approx(1.0, rel=1e-3)                # deg per 100 pairs
    assert r["r_rel"] > 0.5 and r["r_rel_no_pitch_drift"] < 1e-3
    r = length_heading_split(gt, gt)
    assert r["pitch_drift"] == pytest.approx(0.0, abs=1e-9) and r["r_rel_no_pitch_drift"] < 1e-6
