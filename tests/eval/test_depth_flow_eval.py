"""hybrid_vo.eval.depth_eval / flow_eval (``hybrid-vo eval depth|flow``): metrics of known
predictions, world and clip parsing."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.eval.depth_eval import BANDS, evaluate, garg_crop, parse_worlds
from hybrid_vo.eval.flow_eval import parse_real, score_backend, score_synthetic


def _depth_samples(n=3):
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n):
        gt = rng.uniform(2.0, 70.0, (40, 60))
        gt[::7, ::5] = 0.0  # invalid pixels
        out.append({"gt": gt})
    return out


def test_depth_scaled_prediction_metric_and_median_scaled():
    samples = _depth_samples()
    r = evaluate(lambda s: 1.1 * s["gt"], samples, crop=False)
    assert r["metric"]["abs_rel"] == pytest.approx(0.1) and r["metric"]["a1"] == 1.0
    assert r["median_scaled"]["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert r["median_scaled"]["median_scale"] == pytest.approx(1 / 1.1)
    assert r["metric"]["images"] == 3 and r["metric"]["pixels"] == sum(int((s["gt"] > 0).sum()) for s in samples)
    for lo, hi in BANDS:
        band = r["by_band"][f"{lo}-{hi} m"]
        assert band["abs_rel"] == pytest.approx(0.1) and band["median_ratio"] == pytest.approx(1.1)


def test_depth_far_band_error_shows_in_its_band_only_and_crop_limits_pixels():
    samples = _depth_samples()
    pred = lambda s: np.where(s["gt"] >= 40, 0.5 * s["gt"], s["gt"])  # noqa: E731
    r = evaluate(pred, samples, crop=False)
    assert r["by_band"]["0-10 m"]["abs_rel"] == pytest.approx(0.0)
    assert r["by_band"]["40-80 m"]["median_ratio"] == pytest.approx(0.5)
    cropped = evaluate(pred, samples, crop=True)
    m = garg_crop(40, 60)
    assert cropped["metric"]["pixels"] == sum(int(((s["gt"] > 0) & m).sum()) for s in samples)
    assert 0 < m.mean() < 0.6


def test_flow_scores_of_exact_and_offset_flow():
    rng = np.random.default_rng(1)
    img1 = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
    img2 = np.roll(img1, 2, axis=1)  # the scene moved 2 px right: flow (2, 0)
    gt = np.zeros((48, 64, 2), np.float32)
    gt[..., 0] = 2.0

    def exact(a, b):
        f = np.zeros(a.shape[:2] + (2,), np.float32)
        f[..., 0] = 2.0 if a is img1 else -2.0
        return f

    r = score_backend(exact, [(img1, img2, gt, None)], [(img1, img2)])
    assert r["synthetic"]["epe"] == pytest.approx(0.0) and r["synthetic"]["outliers"] == 0.0
    assert r["real_kitti"]["photometric_l1"] < 1.0 and r["synthetic"]["fb_coverage"] > 0.9
    off = score_backend(lambda a, b: exact(a, b) + np.float32([1.0, 0.0]), [(img1, img2, gt, None)], [(img1, img2)])
    assert off["synthetic"]["epe"] == pytest.approx(1.0)
    assert off["real_kitti"]["photometric_l1"] > 20.0  # random texture, 1 px off


def test_flow_error_by_displacement_band_and_on_moving_objects():
    rng = np.random.default_rng(2)
    img = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
    gt = np.zeros((48, 64, 2), np.float32)
    gt[:, 32:, 0] = 10.0                        # the right half moves 10 px: the 8-32 px band
    moving = np.zeros((48, 64), bool)
    moving[:10, :10] = True                     # a mover in the still half

    def est(a, b):                              # exact, but 0.5 px off on the moving pixels
        f = gt.copy()
        f[moving, 1] += 0.5
        return f

    s = score_synthetic(est, [(img, img, gt, moving)])
    assert s["epe_moving"] == pytest.approx(0.5) and s["pixels_moving"] == 100
    assert s["epe_by_displacement"]["0-2 px"] == pytest.approx(0.5 * 100 / (48 * 32))
    assert s["epe_by_displacement"]["8-32 px"] == pytest.approx(0.0)
    assert s["epe_by_displacement"][">=32 px"] is None and s["pixels_by_displacement"] == [48 * 32, 0, 48 * 32, 0]


def test_world_and_clip_parsing():
    assert parse_worlds("5:2000:60, 07:2001") == [("05", 2000, 60), ("07", 2001, 20)]
    assert parse_worlds("") == []
    assert parse_real("0/2,09/0") == [("00", 2), ("09", 0)]
    for bad in ("05", "05:x:3", "05:1:2:3", "05:1:1"):
        with pytest.raises(InputError, match="--synth"):
            parse_worlds(bad)
    with pytest.raises(InputError, match="--real"):
        parse_real("00")
