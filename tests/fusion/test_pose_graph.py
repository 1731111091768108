"""PoseGraph: fusion beats each stream, robust kernels, graduated non-convexity, iSAM2 = batch,
analytic marginals, covariance conventions, NEES."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.fusion import PoseGraph, cov_first_to_local, mean_nees, nees, relative_pose_error
from hybrid_vo.geometry.se3 import perturb_pose
from hybrid_vo.geometry.se3 import accumulate, adjoint, invert, pose_from_xyz_euler, relative_poses


def gt_motion(n: int, rng) -> np.ndarray:
    """(n, 4, 4) car-like relative motions: ~1 m forward, small turns."""
    t = np.c_[rng.normal(0, 0.02, n), rng.normal(0, 0.01, n), 1.0 + rng.normal(0, 0.1, n)]
    e = np.c_[rng.normal(0, 0.002, n), rng.normal(0, 0.03, n), rng.normal(0, 0.002, n)]
    return pose_from_xyz_euler(t, e)


def noisy(rel: np.ndarray, cov: np.ndarray, rng) -> np.ndarray:
    L = np.linalg.cholesky(cov)
    return np.stack([perturb_pose(T, L @ rng.normal(size=6)) for T in rel])


COV_A = np.diag([0.002**2, 0.002**2, 0.002**2, 0.10**2, 0.10**2, 0.10**2])  # good rotation
COV_B = np.diag([0.02**2, 0.02**2, 0.02**2, 0.02**2, 0.02**2, 0.02**2])     # good translation


def _rel_err(rel_est, rel_gt):
    e = relative_pose_error(rel_est, rel_gt)
    return np.sqrt(np.mean(np.sum(e[:, :3] ** 2, 1))), np.sqrt(np.mean(np.sum(e[:, 3:] ** 2, 1)))


def test_fusion_of_two_streams_beats_each():
    rng = np.random.default_rng(0)
    rel_gt = gt_motion(150, rng)
    a, b = noisy(rel_gt, COV_A, rng), noisy(rel_gt, COV_B, rng)
    g = PoseGraph()
    for k in range(len(rel_gt)):
        g.add_relative(k, k + 1, a[k], COV_A, source="a")
        g.add_relative(k, k + 1, b[k], COV_B, source="b")
    poses = g.optimize()
    assert poses.shape == (151, 4, 4)
    rf, tf = _rel_err(relative_poses(poses), rel_gt)
    ra, ta = _rel_err(a, rel_gt)
    rb, tb = _rel_err(b, rel_gt)
    assert rf < 1.1 * ra and rf < 0.5 * rb
    assert tf < 0.5 * ta and tf < 1.1 * tb
    # and the whole trajectory is better than either dead-reckoned stream
    gt = accumulate(rel_gt)
    end = lambda P: np.linalg.norm(P[-1, :3, 3] - gt[-1, :3, 3])
    ate = lambda P: np.sqrt(np.mean(np.sum((P[:, :3, 3] - gt[:, :3, 3]) ** 2, 1)))
    assert ate(poses) < ate(accumulate(a)) and ate(poses) < ate(accumulate(b))
    assert end(poses) < max(end(accumulate(a)), end(accumulate(b)))


@pytest.mark.parametrize("kernel", ["huber", "cauchy"])
def test_robust_kernel_rejects_an_outlier_factor(kernel):
    rng = np.random.default_rng(1)
    rel_gt = gt_motion(30, rng)
    cov = np.diag([0.003**2] * 3 + [0.03**2] * 3)
    a, b = noisy(rel_gt, cov, rng), noisy(rel_gt, cov, rng)
    b[10] = b[10] @ pose_from_xyz_euler(np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.2, 0.0]))

    def fused(robust):
        g = PoseGraph()
        for k in range(len(rel_gt)):
            g.add_relative(k, k + 1, a[k], cov, source="a", robust=robust)
            g.add_relative(k, k + 1, b[k], cov, source="b", robust=robust)
        return relative_poses(g.optimize())[10], g

    plain, _ = fused(None)
    rob, g = fused(kernel)
    err_plain = np.linalg.norm(relative_pose_error(plain, rel_gt[10])[0, 3:])
    err_rob = np.linalg.norm(relative_pose_error(rob, rel_gt[10])[0, 3:])
    assert err_plain > 0.5  # the outlier pulls a plain least-squares fit by ~1 m
    assert err_rob < 0.15 and err_rob < 0.2 * err_plain
    # the outlier factor stands out in the residuals
    chi2_b = g.factor_errors("b")
    assert int(np.argmax(chi2_b)) == 10


def _two_streams(a, b, cov, robust=None, gnc=None, skips=None):
    """Streams a and b on every pair, and stride-2 factors ``skips`` (M-1, 4, 4) when given."""
    g = PoseGraph(gnc_probability=gnc)
    for k in range(len(a)):
        g.add_relative(k, k + 1, a[k], cov, source="a", robust=robust)
        g.add_relative(k, k + 1, b[k], cov, source="b", robust=robust)
    for k in range(0 if skips is None else len(skips)):
        g.add_relative(k, k + 2, skips[k], 2 * cov, source="skip", robust=robust)
    return g


def test_gnc_drops_a_confident_wrong_factor_that_huber_only_shrinks():
    # the failure it is for: one stream's factor 15 sigma off in translation, as confident
    # as the rest, while the other stream and the stride-2 factors agree; a Huber kernel
    # still lets it pull the pair, GNC leaves it out entirely
    rng = np.random.default_rng(3)
    rel_gt = gt_motion(30, rng)
    cov = np.diag([0.003**2] * 3 + [0.03**2] * 3)
    a, b = noisy(rel_gt, cov, rng), noisy(rel_gt, cov, rng)
    skips = noisy(np.stack([rel_gt[k] @ rel_gt[k + 1] for k in range(29)]), 2 * cov, rng)
    b[10] = b[10] @ pose_from_xyz_euler(np.array([0.0, 0.0, -0.45]), np.array([0.0, 0.0, 0.0]))
    err = lambda g: np.linalg.norm(relative_pose_error(relative_poses(g.optimize())[10], rel_gt[10])[0, 3:])
    huber = _two_streams(a, b, cov, robust="huber", skips=skips)
    gnc = _two_streams(a, b, cov, gnc=0.99, skips=skips)
    e_huber, e_gnc = err(huber), err(gnc)
    assert e_huber > 0.04                      # Huber: still pulled by 5 cm (k = 3 sigma)
    assert e_gnc < 0.03 and e_gnc < 0.5 * e_huber
    out = [(f.source, f.i) for f in gnc.rejected()]
    assert ("b", 10) in out and len(out) <= 3  # at 99 %, about one of 89 good factors goes too
    assert gnc.inlier_weights is not None and np.isin(gnc.inlier_weights, (0.0, 1.0)).all()
    # the marginals are those of the inliers: pair 10 rests on stream a alone
    all_in = _two_streams(a, b, cov, skips=skips)
    all_in.optimize()
    m_gnc, m_all = gnc.marginal_covariances(), all_in.marginal_covariances()
    assert np.all(np.isfinite(m_gnc))
    assert np.trace(m_gnc[11][3:, 3:]) > np.trace(m_all[11][3:, 3:])
    # where no factor's chi^2 exceeds the threshold GNC is least squares
    clean = noisy(rel_gt, cov, rng)
    np.testing.assert_allclose(_two_streams(a, clean, cov, gnc=1 - 1e-9, skips=skips).optimize(),
                               _two_streams(a, clean, cov, skips=skips).optimize(), atol=1e-6)


def test_gnc_never_leaves_a_pose_unconnected():
    # pair 5's two measurements disagree by 2 m, each 3 cm sure: whichever GNC rejects, the
    # frames after 5 must stay tied to those before (a rejected gap is kept as known inliers)
    rng = np.random.default_rng(4)
    rel_gt = gt_motion(12, rng)
    cov = np.diag([0.003**2] * 3 + [0.03**2] * 3)
    a, b = rel_gt.copy(), rel_gt.copy()
    a[5] = a[5] @ pose_from_xyz_euler(np.array([0.0, 0.0, 1.0]), np.zeros(3))
    b[5] = b[5] @ pose_from_xyz_euler(np.array([0.0, 0.0, -1.0]), np.zeros(3))
    g = PoseGraph(gnc_probability=0.99)
    for k in range(len(rel_gt)):
        g.add_relative(k, k + 1, a[k], cov, source="a")
        if k == 5:
            g.add_relative(k, k + 1, b[k], cov, source="b")
    poses = g.optimize()
    length = np.linalg.norm(relative_poses(poses)[5][:3, 3])
    true = np.linalg.norm(rel_gt[5][:3, 3])
    assert true - 1.05 < length < true + 1.05          # between the two, not left at random
    assert np.all(np.isfinite(g.marginal_covariances()))
    assert g._gap_factors(g.inlier_weights > 0.5) == []
    assert len(g.rejected()) == 1                       # one of the two is bridged, not both
    # four measurements of one pair at 0, 1, 2 and 31 m, all rejected: the bridge is one of
    # them, not their least-squares average (8.5 m)
    g = PoseGraph(gnc_probability=0.99)
    for k in range(len(rel_gt)):
        for n, dz in enumerate((0.0, 1.0, 2.0, 31.0) if k == 5 else (0.0,)):
            T = rel_gt[k].copy()
            if k == 5:
                T[:3, 3] = T[:3, 3] / np.linalg.norm(T[:3, 3]) * dz if dz else 0.0
                T[:3, :3] = np.eye(3)
            g.add_relative(k, k + 1, T, cov, source=f"s{n}")
    length = np.linalg.norm(relative_poses(g.optimize())[5][:3, 3])
    assert min(abs(length - d) for d in (0.0, 1.0, 2.0, 31.0)) < 0.05
    assert len(g.rejected()) == 3


def test_gnc_state_follows_the_graph_and_ignores_kernels():
    rng = np.random.default_rng(5)
    rel_gt = gt_motion(20, rng)
    cov = np.diag([0.003**2] * 3 + [0.03**2] * 3)
    a, b = noisy(rel_gt, cov, rng), noisy(rel_gt, cov, rng)
    b[7] = b[7] @ pose_from_xyz_euler(np.array([0.0, 0.0, -0.5]), np.zeros(3))
    skips = noisy(np.stack([rel_gt[k] @ rel_gt[k + 1] for k in range(19)]), 2 * cov, rng)
    plain = _two_streams(a, b, cov, gnc=0.99, skips=skips)
    kernels = _two_streams(a, b, cov, gnc=0.99, skips=skips, robust="huber")
    np.testing.assert_allclose(kernels.optimize(), plain.optimize(), atol=1e-9)
    np.testing.assert_allclose(kernels.marginal_covariances(), plain.marginal_covariances(), rtol=1e-6,
                               atol=1e-14)
    assert ("b", 7) in [(f.source, f.i) for f in plain.rejected()]
    plain.add_relative(20, 21, rel_gt[0], cov)         # a new factor: the old weights are void
    assert plain.inlier_weights is None and plain.rejected() == []
    plain.optimize()
    assert len(plain.inlier_weights) == plain.graph.size()


def test_gnc_is_batch_only_and_checked():
    # (isam2 cannot re-solve the whole graph each frame: the online graph takes Huber)
    with pytest.raises(ValueError, match="gnc_probability"):
        PoseGraph(gnc_probability=1.0)
    g = PoseGraph(gnc_probability=0.99)
    g.add_relative(0, 1, np.eye(4), np.eye(6) * 1e-4)
    with pytest.raises(ValueError, match="batch only"):
        g.update()
    from hybrid_vo.fusion.streams import StreamFusion
    from hybrid_vo.odometry.config import FusionConfig
    online = StreamFusion(FusionConfig(robust="gnc", mode="isam2"), None, 3)
    assert online.graph.gnc_probability is None and online.robust == "huber"
    batch = StreamFusion(FusionConfig(robust="gnc"), None, 3)
    assert batch.graph.gnc_probability == 0.99 and batch.robust is None


def test_isam2_matches_batch():
    rng = np.random.default_rng(2)
    rel_gt = gt_motion(40, rng)
    a, b = noisy(rel_gt, COV_A, rng), noisy(rel_gt, COV_B, rng)
    online = PoseGraph()
    for k in range(len(rel_gt)):
        online.add_relative(k, k + 1, a[k], COV_A, source="a")
        online.add_relative(k, k + 1, b[k], COV_B, source="b")
        est = online.update()
        assert est.shape == (k + 2, 4, 4)
    est = online.update(extra_iterations=3)
    batch = PoseGraph()
    for k in range(len(rel_gt)):
        batch.add_relative(k, k + 1, a[k], COV_A, source="a")
        batch.add_relative(k, k + 1, b[k], COV_B, source="b")
    ref = batch.optimize()
    np.testing.assert_allclose(est, ref, atol=1e-4)
    np.testing.assert_allclose(online.marginal_covariances(), batch.marginal_covariances(),
                               rtol=1e-3, atol=1e-10)


def test_marginals_analytic_chain_and_fusion():
    """Chain: Sigma_1 = Ad(T^-1) Sigma_0 Ad(T^-1)^T + Sigma_rel (local tangents).
    Two parallel measurements: information adds."""
    T = pose_from_xyz_euler(np.array([0.3, 0.1, 1.5]), np.array([0.1, -0.2, 0.05]))
    S0 = np.diag([0.01, 0.02, 0.03, 0.1, 0.2, 0.3]) ** 2
    Sr = np.diag([0.02, 0.01, 0.03, 0.05, 0.04, 0.2]) ** 2
    g = PoseGraph(prior_cov=S0)
    g.add_relative(0, 1, T, Sr, cov_frame="local")
    g.optimize()
    M = g.marginal_covariances()
    A = adjoint(invert(T))
    np.testing.assert_allclose(M[1], A @ S0 @ A.T + Sr, rtol=1e-6, atol=1e-12)

    Sa, Sb = np.diag([1, 2, 3, 4, 5, 6]) * 1e-4, np.diag([6, 5, 4, 3, 2, 1]) * 1e-4
    g = PoseGraph(prior_sigmas=(1e-9, 1e-9))
    g.add_relative(0, 1, T, Sa, cov_frame="local")
    g.add_relative(0, 1, T, Sb, cov_frame="local")
    g.optimize()
    expect = np.linalg.inv(np.linalg.inv(Sa) + np.linalg.inv(Sb))
    np.testing.assert_allclose(g.marginal_covariances()[1], expect, rtol=1e-5, atol=1e-12)


def test_first_frame_convention_matches_sampling():
    """A covariance given in the frame of the first pose, converted for GTSAM, must equal the
    empirical covariance of GTSAM's local error of samples drawn in that convention."""
    import gtsam

    rng = np.random.default_rng(3)
    T = pose_from_xyz_euler(np.array([0.5, 0.0, 1.0]), np.array([0.4, 0.1, 0.0]))
    C = np.diag([0.01, 0.02, 0.005, 0.05, 0.02, 0.1]) ** 2
    xs = np.stack([gtsam.Pose3.Logmap(gtsam.Pose3(T).between(gtsam.Pose3(perturb_pose(T, x))))
                   for x in rng.multivariate_normal(np.zeros(6), C, 4000)])
    emp = np.cov(xs.T)

    def normalised_gap(expected):
        d = 1.0 / np.sqrt(np.diag(expected))
        return np.abs((emp - expected) * np.outer(d, d)).max()

    assert normalised_gap(cov_first_to_local(T, C)) < 0.1
    assert normalised_gap(C) > 0.3  # the unconverted covariance is measurably wrong


def test_nees_is_near_dof_when_calibrated_and_flags_overconfidence():
    rng = np.random.default_rng(4)
    rel_gt = gt_motion(800, rng)
    est = noisy(rel_gt, COV_B, rng)
    covs = np.repeat(COV_B[None], len(est), 0)
    assert mean_nees(est, covs, rel_gt) == pytest.approx(6.0, rel=0.1)
    assert mean_nees(est, covs / 4, rel_gt) == pytest.approx(24.0, rel=0.1)
    assert nees(est, covs, rel_gt, dims=slice(3, 6)).mean() == pytest.approx(3.0, rel=0.1)


def test_bad_input_is_refused():
    g = PoseGraph()
    with pytest.raises(ValueError, match="positive definite"):
        g.add_relative(0, 1, np.eye(4), np.zeros((6, 6)))
    with pytest.raises(ValueError, match="rotation"):
        g.add_relative(0, 1, np.diag([2.0, 1, 1, 1]), np.eye(6))
    with pytest.raises(ValueError, match="neither pose"):
        g.add_relative(5, 6, np.eye(4), np.eye(6))
    g.add_relative(0, 1, np.eye(4), np.eye(6))
    g.add_relative(1, 2, np.eye(4), np.eye(6))
    assert g.optimize().shape == (3, 4, 4)
