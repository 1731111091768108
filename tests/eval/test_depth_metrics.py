"""Depth (Eigen) and flow (EPE, KITTI outliers) metrics on hand-made cases."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.eval.depth_metrics import depth_errors, flow_errors


def test_depth_errors_known_values():
    gt = np.full((4, 5), 10.0)
    gt[0, 0] = 0.0  # invalid
    m = depth_errors(gt * 1.1, gt)
    assert m["n"] == 19 and m["abs_rel"] == pytest.approx(0.1) and m["rmse"] == pytest.approx(1.0)
    assert m["sq_rel"] == pytest.approx(0.1) and m["rmse_log"] == pytest.approx(np.log(1.1))
    assert m["a1"] == 1.0
    m = depth_errors(gt * 1.9, gt)  # 1.25^2 = 1.5625 < 1.9 < 1.25^3 = 1.953
    assert m["a1"] == 0.0 and m["a2"] == 0.0 and m["a3"] == 1.0
    s = depth_errors(gt * 3.0, gt, median_scaling=True)
    assert s["scale"] == pytest.approx(1 / 3) and s["abs_rel"] == pytest.approx(0.0)
    assert depth_errors(gt, np.zeros_like(gt))["abs_rel"] is None
    with pytest.raises(InputError):
        depth_errors(gt[:2], gt)


def test_flow_errors():
    gt = np.zeros((3, 4, 2))
    gt[..., 0] = 100.0
    pred = gt.copy()
    pred[0, 0] = [104.0, 0.0]  # EPE 4 > 3 px but < 5 % of 100: not an outlier
    pred[1, 1] = [90.0, 0.0]   # EPE 10: outlier
    m = flow_errors(pred, gt)
    assert m["n"] == 12 and m["epe"] == pytest.approx(14 / 12) and m["outliers"] == pytest.approx(1 / 12)
    assert flow_errors(pred, gt, mask=np.zeros((3, 4), bool))["epe"] is None


def test_confidence_report_sizes_and_ranks_the_error():
    """A predicted error equal to the true one ranks it perfectly (rho 1) and keeps the small
    errors; a shuffled prediction ranks nothing (|rho| small) and keeps the mean error."""
    from hybrid_vo.eval.depth_metrics import confidence_report

    rng = np.random.default_rng(0)
    true = rng.exponential(0.15, 20000)
    conf = np.exp(-true / 0.1)
    r = confidence_report(true, true, conf)
    assert r["spearman"] == pytest.approx(1.0) and r["pixels"] == 20000
    assert r["mean_pred_rel"] == pytest.approx(r["mean_true_rel"])
    k = r["kept"]["0.5"]   # conf >= 0.5 <=> error <= 0.0693
    assert k["share"] == pytest.approx(np.mean(true <= 0.1 * np.log(2)), abs=1e-4)
    assert k["abs_rel_kept"] < 0.04 < 0.15 < k["abs_rel_dropped"]
    shuffled = rng.permutation(true)
    s = confidence_report(true, shuffled, np.exp(-shuffled / 0.1))
    assert abs(s["spearman"]) < 0.03
    assert s["kept"]["0.5"]["abs_rel_kept"] == pytest.approx(true.mean(), rel=0.05)


def test_confidence_report_edge_cases():
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.depth_metrics import confidence_report

    assert confidence_report(np.array([0.1]), np.array([0.1]), np.array([0.4]))["spearman"] is None
    r = confidence_report(np.array([0.1, 0.2]), np.array([0.3, 0.3]), np.array([0.9, 0.9]))
    assert r["spearman"] is None and r["kept"]["0.5"]["abs_rel_dropped"] is None
    with pytest.raises(InputError, match="one length"):
        confidence_report(np.zeros(3), np.zeros(2), np.zeros(3))
