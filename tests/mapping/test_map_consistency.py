"""Multi-view depth consistency on the analytic scene: exact depth agrees across frames, wrong
patches do not, and a map fused with the check keeps fewer false surfaces."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.mapping.consistency import ConsistencyConfig, consistent_mask, depth_agreement
from hybrid_vo.mapping.map_builder import MapConfig
from hybrid_vo.mapping.metrics import map_quality
from map_scene import INTR, forward_poses, render_depth, surface_samples
from test_map_builder import CFG, corrupt


def test_exact_depth_agrees_with_the_next_frame_and_a_wrong_patch_does_not():
    T = forward_poses(2, step=0.5)
    d0, d1 = render_depth(T[0]), render_depth(T[1])
    agree = depth_agreement(d0, T[0], d1, T[1], INTR, rel_tol=0.02)
    # everything frame 1 still sees agrees: only the bottom rows (the ground the camera passes
    # over) and the image borders leave its view
    assert agree[:30].mean() > 0.9
    assert not agree[d0 == 0].any()
    bad = d0.copy()
    bad[10:20, 40:56] *= 0.8
    agree_bad = depth_agreement(bad, T[0], d1, T[1], INTR, rel_tol=0.02)
    assert agree_bad[10:20, 40:56].mean() < 0.05
    np.testing.assert_array_equal(agree_bad[25:30], agree[25:30])


def test_consistent_mask_counts_neighbours_and_needs_min_agree():
    T = forward_poses(5, step=0.4)
    depths = {i: render_depth(P) for i, P in enumerate(T)}
    depths[1] = depths[1].copy()
    depths[1][5:15, 30:60] *= 0.7          # one neighbour of frame 2 is wrong there
    one = consistent_mask(2, depths, T, INTR, ConsistencyConfig(neighbours=2, rel_tol=0.03, min_agree=1))
    three = consistent_mask(2, depths, T, INTR, ConsistencyConfig(neighbours=2, rel_tol=0.03, min_agree=4))
    assert one[5:15, 30:60].mean() > 0.9                 # the other neighbours still agree
    assert three[5:15, 30:60].mean() < 0.1                # all four must agree: frame 1 does not
    assert three.sum() < one.sum()
    off = consistent_mask(2, depths, T, INTR, ConsistencyConfig(neighbours=0))
    np.testing.assert_array_equal(off, depths[2] > 0)


def test_config_refuses_impossible_votes():
    with pytest.raises(InputError, match="min_agree"):
        ConsistencyConfig(neighbours=1, min_agree=3)
    with pytest.raises(InputError, match="rel_tol"):
        ConsistencyConfig(neighbours=1, rel_tol=0.0)


class _Frames:
    """The minimal Sequence fuse_sequence reads: length, intrinsics and images."""

    def __init__(self, n):
        self.intrinsics = INTR
        self.n = n

    def __len__(self):
        return self.n

    def image(self, i):
        return np.full((INTR.height, INTR.width, 3), 128, np.uint8)


def test_fused_map_with_the_check_keeps_fewer_false_surfaces():
    from dataclasses import replace

    from hybrid_vo.mapping.build import fuse_sequence

    T = forward_poses(8, step=0.3)
    rng = np.random.default_rng(5)
    noisy = {i: corrupt(render_depth(P), rng, n_blobs=10) for i, P in enumerate(T)}
    ref = surface_samples(0.05)
    cfg_on = replace(CFG, consistency=ConsistencyConfig(neighbours=2, rel_tol=0.03, min_agree=1))
    plain = fuse_sequence(_Frames(len(T)), T, noisy.__getitem__, CFG, progress=False)
    checked = fuse_sequence(_Frames(len(T)), T, noisy.__getitem__, cfg_on, progress=False)
    q_plain = map_quality(plain.raw_points()[0], ref, 0.2)
    q_checked = map_quality(checked.raw_points()[0], ref, 0.2)
    # the wrong patches differ from frame to frame, so no neighbour confirms them
    assert q_plain.accuracy_share < 0.95
    assert q_checked.accuracy_share > q_plain.accuracy_share + 0.03
    assert q_checked.accuracy_share > 0.96
    assert isinstance(MapConfig().consistency, ConsistencyConfig)
