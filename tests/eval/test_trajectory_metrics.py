"""ATE (none/scale/se3/sim3), RPE, per-step scale error, end-point drift."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.eval.trajectory_metrics import ate, drift, path_length, rpe, scale_errors, umeyama
from hybrid_vo.geometry.se3 import accumulate, make_pose, relative_poses, rot_x, rot_y, so3_exp


def curvy(n=60, seed=0):
    rng = np.random.default_rng(seed)
    rel = [make_pose(rot_y(0.05 * np.sin(k / 5)) @ rot_x(0.01 * rng.normal()), [0.1 * rng.normal(), 0.02, 1.0])
           for k in range(n - 1)]
    return accumulate(np.stack(rel))


def transform(poses, s, R, t):
    out = poses.copy()
    out[:, :3, :3] = R @ poses[:, :3, :3]
    out[:, :3, 3] = s * poses[:, :3, 3] @ R.T + t
    return out


def test_umeyama_recovers_similarity():
    rng = np.random.default_rng(1)
    src = rng.normal(size=(30, 3))
    R = so3_exp([0.3, -0.2, 0.5])
    s, R2, t = umeyama(src, 2.5 * src @ R.T + [1, 2, 3], with_scale=True)
    assert s == pytest.approx(2.5) and np.allclose(R2, R) and np.allclose(t, [1, 2, 3])


def test_ate_alignments():
    gt = curvy()
    R, t = so3_exp([0.1, 0.7, -0.2]), np.array([5.0, -1.0, 2.0])
    rigid = transform(gt, 1.0, R, t)
    assert ate(gt, gt, align="none").rmse == pytest.approx(0.0, abs=1e-12)
    assert ate(gt, rigid, align="none").rmse > 1.0
    assert ate(gt, rigid, align="se3").rmse == pytest.approx(0.0, abs=1e-9)
    sim = transform(gt, 0.3, R, t)
    assert ate(gt, sim, align="se3").rmse > 1.0
    r = ate(gt, sim, align="sim3")
    assert r.rmse == pytest.approx(0.0, abs=1e-9) and r.scale == pytest.approx(1 / 0.3)
    half = transform(gt, 0.5, np.eye(3), np.zeros(3))
    assert ate(gt, half, align="scale").rmse == pytest.approx(0.0, abs=1e-9)
    assert ate(gt, half, align="none").rmse == pytest.approx(
        np.sqrt(np.mean(np.sum((0.5 * gt[:, :3, 3]) ** 2, axis=1))))
    # aligned poses are consistent with the reported alignment
    np.testing.assert_allclose(r.aligned[:, :3, 3], gt[:, :3, 3], atol=1e-9)
    with pytest.raises(InputError, match="align must be one of"):
        ate(gt, gt, align="affine")


def test_rpe_per_pair():
    gt = curvy()
    err = make_pose(rot_y(np.deg2rad(1.0)), [0.0, 0.0, 0.01])
    est = accumulate(relative_poses(gt) @ err)
    r = rpe(gt, est)
    assert len(r.trans) == len(gt) - 1
    np.testing.assert_allclose(r.rot, 1.0, atol=1e-9)
    np.testing.assert_allclose(r.trans, 0.01, atol=1e-9)
    assert rpe(gt, gt, delta=5).trans_rmse == pytest.approx(0.0, abs=1e-9)
    assert rpe(gt[:1], gt[:1]).to_dict()["pairs"] == 0


def test_scale_errors_skip_stationary_steps():
    gt = curvy(20)
    rel = relative_poses(gt)
    rel[5, :3, 3] = 0.0  # the car stops for a step
    gt = accumulate(rel)
    rel_est = rel.copy()
    rel_est[:, :3, 3] *= 1.1
    rel_est[5, :3, 3] = [0.0, 0.0, 0.01]
    s = scale_errors(gt, accumulate(rel_est))
    assert not s.valid[5] and np.isnan(s.ratio_minus_one[5])
    np.testing.assert_allclose(s.ratio_minus_one[s.valid], 0.1, atol=1e-9)
    assert s.mean_abs == pytest.approx(0.1) and s.to_dict()["steps"] == 18


def test_drift_of_a_short_run():
    gt = np.stack([make_pose(np.eye(3), [0, 0, k]) for k in range(51)])  # 50 m
    est = gt.copy()
    est[:, :3, 3] *= 1.02
    d = drift(gt, est)
    assert d.length_m == pytest.approx(50.0) and d.trans_m == pytest.approx(1.0)
    assert d.trans_pct == pytest.approx(2.0) and d.rot_deg == pytest.approx(0.0, abs=1e-6)
    assert path_length(gt) == pytest.approx(50.0)
    assert drift(gt[:1], gt[:1]).trans_pct is None


def test_bad_input():
    with pytest.raises(InputError, match="9 poses but the ground truth has 10"):
        ate(curvy(10), curvy(9))
    bad = curvy(10)
    bad[2, 1, 1] = np.inf
    with pytest.raises(InputError, match="NaN or infinite"):
        rpe(curvy(10), bad)
