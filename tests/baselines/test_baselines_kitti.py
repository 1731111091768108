"""The baselines on the real KITTI clips of ../shared/data (skipped when absent).

Measured (full resolution, camera 0, sequence 01 frames 0-50; see the report of
hybrid-vo eval baselines): the fixed-height mono baseline's per-frame translation error is
7 % of the step (median), scale ratio 0.94 (the highway road is poorly textured and the
paper's pitch -0.03 is ~0.01 rad off for this camera: pitch -0.02 gives 0.99). The
tolerances below leave a margin over those figures.
"""
from __future__ import annotations

import numpy as np
import pytest

from baselines.common import per_frame_errors
from baselines.mono_fixed_height import run_mono_fixed_height


@pytest.fixture(scope="module")
def kitti01(kitti_root):
    from hybrid_vo.datasets.kitti import KittiOdometry

    return KittiOdometry(kitti_root, "01", camera=0, frames=(0, 51), size=None)


def test_mono_fixed_height_on_kitti_01(kitti01):
    assert len(kitti01) == 51
    poses, info = run_mono_fixed_height(kitti01, progress=False)
    assert info["n_failed"] == 0
    gt = np.linalg.inv(kitti01.poses[0]) @ kitti01.poses
    err = per_frame_errors(gt, poses)
    rel = err["trans_err_m"] / err["gt_step_m"]
    assert np.median(rel) < 0.12
    assert np.mean(rel < 0.20) >= 0.9
    assert 0.85 < np.nanmedian(err["scale_ratio"]) < 1.1
    assert np.mean(err["rot_err_deg"]) < 0.15
    # the end point after ~52 m of highway
    assert np.linalg.norm(poses[-1, :3, 3] - gt[-1, :3, 3]) < 0.15 * 52


@pytest.mark.parametrize("seq_id", ["02", "09"])
def test_stereo_pnp_on_kitti_colour_clips(kitti_root, seq_id):
    """Measured at 621x188: per-frame error 0.7-4 % of the step (02), 1.3-8.5 % (09),
    rotation error below 0.06 deg."""
    from baselines.stereo_pnp import run_stereo_pnp
    from hybrid_vo.datasets.kitti import KittiOdometry

    seq = KittiOdometry(kitti_root, seq_id, camera=2, size=(621, 188))
    poses, info = run_stereo_pnp(seq, progress=False)
    assert info["n_failed"] == 0
    gt = np.linalg.inv(seq.poses[0]) @ seq.poses
    err = per_frame_errors(gt, poses)
    rel = err["trans_err_m"] / err["gt_step_m"]
    assert np.median(rel) < 0.06 and rel.max() < 0.15
    assert err["rot_err_deg"].max() < 0.15
