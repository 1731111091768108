"""The road stream's factor in the graph: its length information fixes a stream's scale bias,
its loose rotation and direction leave the rest to the other streams, and its 1-dof NEES."""
from __future__ import annotations

import numpy as np

from hybrid_vo.fusion.streams import fuse
from hybrid_vo.geometry.se3 import perturb_pose
from hybrid_vo.geometry.se3 import accumulate, pose_from_xyz_euler, relative_poses
from hybrid_vo.odometry.config import FusionConfig, RoadStreamConfig
from hybrid_vo.odometry.results import StreamResults
from hybrid_vo.road.measurement import length_covariance, length_nees


def _streams(n: int, rng, pnp_scale: float = 1.12, road_rel: float = 0.03):
    t = np.c_[rng.normal(0, 0.02, n), np.zeros(n), 1.0 + 0.3 * np.sin(np.arange(n) / 9)]
    e = np.c_[np.zeros(n), 0.02 * np.sin(np.arange(n) / 7), np.zeros(n)]
    rel = pose_from_xyz_euler(t, e)
    r = StreamResults.empty(n, ("pnp", "lvo", "road"))
    cfg = RoadStreamConfig()
    for k in range(n):
        cov_p = np.diag([1e-6] * 3 + [1e-4] * 3)
        T = perturb_pose(rel[k], rng.multivariate_normal(np.zeros(6), cov_p))
        T[:3, 3] *= pnp_scale                                  # the learned depth reads long
        # PnP's covariance carries the depth-scale term along t (DepthConfig.scale_sigma_learned)
        cov_p[3:, 3:] += 0.09**2 * np.outer(T[:3, 3], T[:3, 3])
        r.set("pnp", k, T, cov_p, True, "ok")
        Tr = T.copy()                                          # PnP's rotation and direction ...
        L = np.linalg.norm(rel[k][:3, 3]) * (1 + road_rel * rng.standard_normal())
        Tr[:3, 3] = T[:3, 3] / np.linalg.norm(T[:3, 3]) * L   # ... with the road's length
        r.set("road", k, Tr, length_covariance(Tr, (road_rel * L) ** 2, cfg.loose_sigma_rot,
                                               cfg.loose_sigma_perp), True, "ok")
    r.done = n
    return r, accumulate(rel)


def _length(P):
    return np.linalg.norm(relative_poses(P)[:, :3, 3], axis=1).sum()


def test_the_road_length_removes_a_shared_scale_bias():
    r, gt = _streams(120, np.random.default_rng(0))
    cfg = FusionConfig(streams=("pnp", "road"), lvo_align="none")
    fused = fuse(r, cfg, gt[0])[0].optimize()
    pnp_only = fuse(r, FusionConfig(streams=("pnp",), lvo_align="none"), gt[0])[0].optimize()
    assert abs(_length(pnp_only) / _length(gt) - 1.12) < 0.01      # the bias as it was
    # PnP's 9 % scale sigma against the road's 3 %: the bias shrinks about tenfold
    assert abs(_length(fused) / _length(gt) - 1) < 0.025
    # the loose rotation and direction do not move what PnP measured of them
    R_f, R_p = relative_poses(fused)[:, :3, :3], relative_poses(pnp_only)[:, :3, :3]
    assert np.max(np.abs(R_f - R_p)) < 2e-4


def test_length_nees_is_chi2_1_for_calibrated_lengths():
    rng = np.random.default_rng(1)
    n = 4000
    T = np.tile(np.eye(4), (n, 1, 1))
    T_gt = T.copy()
    T_gt[:, :3, 3] = np.c_[rng.normal(0, 0.1, n), np.zeros(n), 1 + rng.uniform(0, 1, n)]
    sd = 0.05 * np.linalg.norm(T_gt[:, :3, 3], axis=1)
    T[:, :3, 3] = T_gt[:, :3, 3] * (1 + 0.05 * rng.standard_normal(n))[:, None]
    cov = np.stack([length_covariance(T[i], sd[i] ** 2, 1.0, 1.0) for i in range(n)])
    v = length_nees(T, cov, T_gt)
    assert abs(np.mean(v) - 1.0) < 0.08 and abs(np.median(v) - 0.455) < 0.05
    assert np.mean(length_nees(T, cov / 4, T_gt)) > 3.5  # over-confident lengths show


def test_dead_reckoning_holds_still_where_the_stream_skipped_a_standstill():
    from hybrid_vo.fusion.streams import dead_reckon

    T = np.tile(np.eye(4), (4, 1, 1))
    T[0, 2, 3] = T[3, 2, 3] = 1.0
    ok = np.array([True, False, False, True])
    P, n_fb = dead_reckon(T, ok, still=np.array([False, True, False, False]))
    steps = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    np.testing.assert_allclose(steps, [1.0, 0.0, 1.0, 1.0])  # still: none; failed: the last motion
    assert n_fb == 1
