"""hybrid_vo.fusion.calibration: NEES-based variance multipliers recover a known
over-confidence, per block, robustly to gross failures, and per skip stride."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.fusion.calibration import block_nees, calibrate_strides, gt_relative, multiplier
from hybrid_vo.geometry import se3


def _stream(rng, n, cov_true, reported_scale, step=None):
    """n noisy relative poses with true covariance cov_true (first frame's axes) reported as
    cov_true / reported_scale (over-confident by that factor per block)."""
    step = se3.pose_from_xyz_euler([0.1, 0.0, 1.0], [0.0, 0.05, 0.0]) if step is None else step
    T_gt = np.repeat(step[None], n, axis=0)
    xi = rng.multivariate_normal(np.zeros(6), cov_true, size=n)
    T = np.stack([se3.make_pose(se3.so3_exp(x[:3]) @ step[:3, :3], step[:3, 3] + x[3:]) for x in xi])
    C = np.repeat((cov_true / np.repeat(reported_scale, 3))[None], n, axis=0)
    return T, C, T_gt


def test_multipliers_recover_known_over_confidence_per_block():
    rng = np.random.default_rng(0)
    cov = np.diag([1e-6, 2e-6, 1e-6, 1e-3, 2e-3, 4e-3])
    T, C, T_gt = _stream(rng, 4000, cov, np.array([2.0, 5.0]))  # rotation 2x, translation 5x
    b = block_nees(T, C, T_gt)
    assert multiplier(b["rot"], robust=False) == pytest.approx(2.0, rel=0.06)
    assert multiplier(b["trans"], robust=False) == pytest.approx(5.0, rel=0.06)
    assert multiplier(b["trans"], robust=True) == pytest.approx(5.0, rel=0.08)  # median / 2.366


def test_robust_multiplier_ignores_gross_failures_and_ok_mask_drops_them():
    rng = np.random.default_rng(1)
    cov = np.diag([1e-6] * 3 + [1e-3] * 3)
    T, C, T_gt = _stream(rng, 2000, cov, np.array([1.0, 1.0]))
    bad = np.zeros(len(T), bool)
    bad[::50] = True  # 2 % gross failures: 1 m off
    T[bad, 2, 3] += 1.0
    b = block_nees(T, C, T_gt)
    assert multiplier(b["trans"], robust=False) > 5.0  # the mean is ruled by the failures
    assert multiplier(b["trans"], robust=True) == pytest.approx(1.0, rel=0.1)
    assert multiplier(block_nees(T, C, T_gt, ok=~bad)["trans"], robust=False) == pytest.approx(1.0, rel=0.08)
    assert np.isnan(multiplier(np.zeros(0), robust=True))


def test_calibrate_strides_gives_skip_scale_relative_to_stride_one():
    rng = np.random.default_rng(2)
    cov = np.diag([1e-6] * 3 + [1e-3] * 3)
    acc = {}
    for s, k in ((1, 2.0), (2, 3.0)):
        parts = [_stream(rng, 1500, cov, np.array([k, k])) for _ in range(2)]
        acc[s] = {blk: [block_nees(*p)[blk] for p in parts] for blk in ("rot", "trans")}
    res = calibrate_strides(acc, robust=False)
    assert res["rot"] == pytest.approx(2.0, rel=0.06) and res["trans"] == pytest.approx(2.0, rel=0.06)
    assert res["skip_cov_scale"] == pytest.approx(1.5, rel=0.08)
    assert res["pairs"] == {1: 3000, 2: 3000} and res["statistic"] == "mean"
    with pytest.raises(ValueError):
        calibrate_strides({2: acc[2]}, robust=False)


def test_gt_relative_is_inv_pk_times_pk_plus_stride():
    P = se3.accumulate(np.stack([se3.pose_from_xyz_euler([0.1 * k, 0, 1], [0.02 * k, 0.01, 0]) for k in range(6)]))
    R = gt_relative(P, 2)
    assert R.shape == (len(P) - 2, 4, 4)
    np.testing.assert_allclose(R[1], np.linalg.inv(P[1]) @ P[3], atol=1e-12)
    with pytest.raises(ValueError):
        gt_relative(P[:2], 2)
