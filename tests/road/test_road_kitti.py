"""The road cue on the real KITTI clips of ../shared/data (skipped when absent).

Measured with this test's loop at 320x96 (RoadStream, PnPConfig defaults): the step-gated
road homography reads the metric step 1.6 % (02, 9 of 9 pairs not flagged) and 0.7 % (08, 6 of
9) off in the median; the learned depth's road factor times the PnP step 10.2 % (8 of 9) and
6.8 % (9 of 9); the road's lab log (git show e593376:docs/road.md) holds the figures of the
other cues. The tolerances leave a
margin over those figures.
"""
from __future__ import annotations

import numpy as np
import pytest


@pytest.mark.parametrize("seq_id", ["02", "08"])
def test_road_stream_on_kitti_colour_clips(kitti_root, seq_id):
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.frontend.depth import load_depth_predictor
    from hybrid_vo.frontend.flow import make_flow_estimator, to_grey
    from hybrid_vo.geometry.pnp import estimate_relative_pose
    from hybrid_vo.road import DATASET_DEFAULTS, RoadConfig, RoadStream
    from hybrid_vo.geometry.se3 import relative_poses

    seq = open_sequence(seq_id, root=kitti_root, camera=2, frames=(0, 10), size=(320, 96))
    h, pitch = DATASET_DEFAULTS[seq.source]
    road = RoadStream(seq.intrinsics, RoadConfig(camera_height_m=h, pitch_rad=pitch))
    flow, depth_net = make_flow_estimator("dis", preset="fast"), load_depth_predictor(None)
    t_true = np.linalg.norm(relative_poses(seq.poses)[:, :3, 3], axis=1)
    step_err, depth_err = [], []
    img = seq.image(0)
    for k in range(len(seq) - 1):
        img1 = seq.image(k + 1)
        depth = depth_net.predict(img, seq.intrinsics)
        fw, bw = flow(img, img1), flow(img1, img)
        p = estimate_relative_pose(fw, depth, seq.intrinsics, flow_bw=bw, grey_k=to_grey(img),
                                   grey_k1=to_grey(img1))
        assert p.ok
        tv, dp = road.pair(img, img1, depth, p.T_rel)
        if tv.ok:
            step_err.append(tv.scale / t_true[k] - 1)
            assert tv.rel_std >= 0.03 - 1e-9          # the floor min_rel_std
        if dp.ok:
            depth_err.append(dp.scale * np.linalg.norm(p.T_rel[:3, 3]) / t_true[k] - 1)
        img = img1
    assert len(step_err) >= 5 and np.median(np.abs(step_err)) < 0.05
    assert len(depth_err) >= 6 and np.median(np.abs(depth_err)) < 0.15


def _sgbm_road_planes(kitti_root, seq_id, camera, frames):
    """The road plane SGBM stereo sees in each frame of a clip (fit_road_plane, the KITTI prior
    camera), at 320x96; returns the planes and the prior (height, pitch)."""
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.road import DATASET_DEFAULTS, RoadConfig, fit_road_plane, points_from_depth, road_region

    seq = open_sequence(seq_id, root=kitti_root, camera=camera, frames=frames, size=(320, 96))
    h, pitch = DATASET_DEFAULTS[seq.source]
    cfg = RoadConfig(camera_height_m=h, pitch_rad=pitch, max_bend_deg=90.0)
    region, sgbm = road_region(seq.intrinsics, cfg), DepthSource(seq, "sgbm")
    planes = [fit_road_plane(points_from_depth(sgbm(i), seq.intrinsics, region)[0], None, cfg)
              for i in range(len(seq))]
    return planes, (h, pitch)


@pytest.mark.parametrize("seq_id", ["02", "08"])
def test_kitti_prior_pitch_matches_the_clips_it_was_set_from(kitti_root, seq_id):
    """In-sample check: DATASET_DEFAULTS' KITTI pitch was set from SGBM stereo on these two
    clips (the road's lab log, "The rig's pitch": 02 -0.010, 08 -0.012 rad), so this only guards
    that the prior and the plane fit still agree with that measurement; the held-out clips
    are the test below."""
    from hybrid_vo.road import pitch_of

    planes, (h, pitch) = _sgbm_road_planes(kitti_root, seq_id, 2, (0, 10))
    assert all(p.ok for p in planes)
    assert abs(np.median([pitch_of(p.normal) for p in planes]) - pitch) < 0.004
    assert np.median([p.height for p in planes]) == pytest.approx(h, rel=0.04)


# Held-out clips (the prior was not set from them): sequence, camera, frames. 00's images are
# sound (only its poses are off: ../shared/data/README.md), and pitch needs no poses.
HELD_OUT_CLIPS = (("00", 2, (0, 10)), ("09", 2, (0, 10)), ("01", 0, (0, 51)))


def test_kitti_prior_pitch_holds_on_clips_it_was_not_set_from(kitti_root):
    """Out-of-sample check of the KITTI prior (-0.012 rad, 1.65 m) against SGBM stereo on the
    held-out clips 00, 09 (colour, frames 0-9) and 01 (grey cameras 0/1, frames 0-50).

    Measured (this test's fit at 320x96): clip medians of the pitch -0.0055 (00), -0.0282 (09),
    -0.0088 (01; its frames drift from -0.041 to +0.002 as the car gathers speed), whose
    median, -0.0088, is 0.0032 rad from the prior and 0.021 from the paper's VISO2-M -0.03;
    the pooled median height 1.672 m (1.3 % over 1.65). The rig's pitch over the road varies
    by about 0.02 rad between clips, so the tolerances are: the median of the clip medians
    within 0.006 rad of the prior (twice what was measured), every clip within 0.02 (09 is
    0.016 off), and the pooled height within 4 %."""
    from hybrid_vo.road import pitch_of
    from baselines.mono_fixed_height import PAPER_CAMERA

    medians, heights = [], []
    for seq_id, camera, frames in HELD_OUT_CLIPS:
        planes, (h, pitch) = _sgbm_road_planes(kitti_root, seq_id, camera, frames)
        assert all(p.ok for p in planes), seq_id
        medians.append(float(np.median([pitch_of(p.normal) for p in planes])))
        heights += [p.height for p in planes]
    held_out = float(np.median(medians))
    assert abs(held_out - pitch) < 0.006, medians
    assert abs(held_out - pitch) < abs(held_out - PAPER_CAMERA[1])   # nearer than the paper's
    assert np.max(np.abs(np.subtract(medians, pitch))) < 0.02, medians
    assert np.median(heights) == pytest.approx(h, rel=0.04)
