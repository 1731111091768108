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
