"""Bivariate Gaussian loss vs scipy, sampling mean, covariance order and PSD, NEES."""
import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from hybrid_vo.geometry.se3 import euler_zyx_to_matrix, pose_from_xyz_euler
from hybrid_vo.lvo.bivariate import (Calibration, bivariate_nll, calibrate, euler_right_jacobian,
                                     gaussian_params, lvo_loss, nees, pose_covariance,
                                     xz_covariance, xz_mean)


def _random_heads(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.zeros((n, 6))
    t[:, 0] = rng.normal(0, 0.1, n)
    t[:, 1] = rng.normal(1, 0.3, n)
    t[:, 2:4] = rng.uniform(-4, 0.5, (n, 2))
    t[:, 4] = rng.uniform(-2.5, 2.5, n)
    t[:, 5] = rng.normal(0, 0.02, n)
    return t


def test_nll_matches_scipy():
    heads = _random_heads(50)
    rng = np.random.default_rng(1)
    gt = np.stack([rng.normal(0, 0.2, 50), rng.normal(1, 0.5, 50)], axis=1)
    nll = bivariate_nll(torch.from_numpy(heads), torch.from_numpy(gt)).numpy()
    S = xz_covariance(heads)
    ref = np.array([-multivariate_normal.logpdf(gt[i], heads[i, :2], S[i]) for i in range(50)])
    np.testing.assert_allclose(nll, ref, rtol=1e-9, atol=1e-9)


def test_nll_stable_at_extremes():
    heads = torch.tensor([[0.0, 1.0, -30.0, 20.0, 50.0, 0.0], [0.0, 1.0, 0.0, 0.0, -50.0, 0.0]],
                         dtype=torch.float32, requires_grad=True)
    gt = torch.tensor([[0.1, 1.1], [0.0, 1.0]])
    nll = bivariate_nll(heads, gt)
    nll.sum().backward()
    assert torch.isfinite(nll).all() and torch.isfinite(heads.grad).all()
    p = gaussian_params(heads)
    assert (p["rho"].abs() < 1).all()


def test_loss_parts_and_gradient():
    heads = torch.from_numpy(_random_heads(8)).float().requires_grad_()
    rot = torch.zeros(8, 3, requires_grad=True)
    t_gt = torch.zeros(8, 3)
    t_gt[:, 2] = 1.0
    e_gt = torch.full((8, 3), np.deg2rad(1.0))
    total, parts = lvo_loss(heads, rot, t_gt, e_gt)
    assert parts["l2_rot_deg2"] == pytest.approx(3.0, rel=1e-5)
    total.backward()
    assert heads.grad.abs().sum() > 0 and rot.grad.abs().sum() > 0


def test_sampling_mean_converges_to_closed_form():
    heads = _random_heads(5, seed=3)
    closed = xz_mean(heads, "closed")
    sampled = xz_mean(heads, "sample", n_samples=10000, rng=np.random.default_rng(0))
    sd = np.sqrt(np.diagonal(xz_covariance(heads), axis1=-2, axis2=-1))
    # standard error of a 10000-sample mean is sd / 100; allow 5 of them
    assert np.all(np.abs(sampled - closed) < 5 * sd / 100)
    assert not np.allclose(sampled, closed, atol=0)  # really sampled
    with pytest.raises(ValueError):
        xz_mean(heads, "median")


def test_euler_jacobian_matches_finite_differences():
    from hybrid_vo.geometry.se3 import so3_log
    e = np.array([0.3, -0.2, 0.1])
    J = euler_right_jacobian(e)
    R0 = euler_zyx_to_matrix(e)
    h = 1e-7
    for k in range(3):
        de = np.zeros(3)
        de[k] = h
        w = so3_log(R0.T @ euler_zyx_to_matrix(e + de)) / h
        np.testing.assert_allclose(w, J[:, k], atol=1e-5)


def test_pose_covariance_order_and_psd():
    head = np.array([0.02, 1.0, np.log(0.05), np.log(0.2), 0.5, 0.0])
    calib = Calibration(var_y=0.01 ** 2, var_euler=(1e-6, 4e-4, 9e-6), sxz_scale=1.0)
    cov = pose_covariance(head, np.zeros(3), np.eye(3), calib)
    assert cov.shape == (6, 6)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    np.testing.assert_allclose(cov, cov.T)
    # rotation first: tangent (wx, wy, wz) <- Euler (e_x, e_y, e_z) at zero
    np.testing.assert_allclose(np.diag(cov)[:3], [9e-6, 4e-4, 1e-6])
    # translation (x, y, z) after it
    np.testing.assert_allclose(np.diag(cov)[3:], [0.05 ** 2, 1e-4, 0.2 ** 2])
    assert cov[3, 5] == pytest.approx(np.tanh(0.5) * 0.05 * 0.2)
    assert np.all(cov[:3, 3:] == 0)


def test_calibration_gives_nominal_nees():
    """Draw errors from the model's own covariance: calibrated NEES must be near 6."""
    rng = np.random.default_rng(4)
    n = 3000
    heads = _random_heads(n, seed=5)
    heads[:, 2:4] = np.log([0.03, 0.1])
    Sxz = xz_covariance(heads) * 4.0            # truth is 4x wider than predicted
    xz_gt = heads[:, :2] + np.einsum("nij,nj->ni", np.linalg.cholesky(Sxz), rng.standard_normal((n, 2)))
    y_gt = heads[:, 5] + rng.normal(0, 0.01, n)
    e_pred = rng.normal(0, 0.01, (n, 3))
    e_gt = e_pred + rng.normal(0, 1, (n, 3)) * np.array([1e-3, 3e-3, 1e-3])
    t_gt = np.stack([xz_gt[:, 0], y_gt, xz_gt[:, 1]], axis=1)
    cal = calibrate(heads, e_pred, t_gt, e_gt)
    assert cal.sxz_scale == pytest.approx(4.0, rel=0.1)
    assert cal.var_y == pytest.approx(1e-4, rel=0.1)
    T_est = pose_from_xyz_euler(np.stack([heads[:, 0], heads[:, 5], heads[:, 1]], 1), e_pred)
    T_gt = pose_from_xyz_euler(t_gt, e_gt)
    covs = np.stack([pose_covariance(heads[i], e_pred[i], T_est[i, :3, :3], cal) for i in range(n)])
    m = nees(T_est[:500], covs[:500], T_gt[:500]).mean()
    assert 5.0 < m < 7.0
    uncal = np.stack([pose_covariance(heads[i], e_pred[i], T_est[i, :3, :3], Calibration()) for i in range(500)])
    assert nees(T_est[:500], uncal, T_gt[:500]).mean() > 20


def test_median_calibration_agrees_on_gaussian_errors_and_ignores_gross_ones():
    """On Gaussian errors both statistics find the same scales; 5 % gross errors inflate the
    mean-matched variances many times and the median-matched ones by a few percent."""
    rng = np.random.default_rng(7)
    n = 4000
    heads = _random_heads(n, seed=8)
    heads[:, 2:4] = np.log([0.03, 0.1])
    Sxz = xz_covariance(heads) * 4.0
    xz_gt = heads[:, :2] + np.einsum("nij,nj->ni", np.linalg.cholesky(Sxz), rng.standard_normal((n, 2)))
    y_gt = heads[:, 5] + rng.normal(0, 0.01, n)
    e_pred = rng.normal(0, 0.01, (n, 3))
    e_gt = e_pred + rng.normal(0, 1e-3, (n, 3))
    t_gt = np.stack([xz_gt[:, 0], y_gt, xz_gt[:, 1]], axis=1)
    mean, med = calibrate(heads, e_pred, t_gt, e_gt), calibrate(heads, e_pred, t_gt, e_gt, statistic="median")
    assert med.sxz_scale == pytest.approx(mean.sxz_scale, rel=0.1) == pytest.approx(4.0, rel=0.1)
    assert med.var_y == pytest.approx(1e-4, rel=0.1)
    assert np.allclose(med.var_euler, 1e-6, rtol=0.15)
    bad = rng.random(n) < 0.05
    t_bad, e_bad = t_gt.copy(), e_gt.copy()
    t_bad[bad] += rng.normal(0, 1.0, (bad.sum(), 3))
    e_bad[bad] += rng.normal(0, 0.05, (bad.sum(), 3))
    mean2, med2 = calibrate(heads, e_pred, t_bad, e_bad), calibrate(heads, e_pred, t_bad, e_bad, statistic="median")
    assert mean2.var_y > 50 * med.var_y and mean2.sxz_scale > 5 * mean.sxz_scale
    assert med2.var_y == pytest.approx(med.var_y, rel=0.2)
    assert med2.sxz_scale == pytest.approx(med.sxz_scale, rel=0.2)
    with pytest.raises(ValueError, match="statistic"):
        calibrate(heads, e_pred, t_gt, e_gt, statistic="mode")


def _whitened(cov_model, samples):
    """Sample covariance of samples (N, 6) whitened by the model covariance: ~I if they agree."""
    L = np.linalg.cholesky(cov_model)
    W = np.linalg.solve(L, np.cov(samples.T))
    return np.linalg.solve(L, W.T)


def test_pose_covariance_matches_sampled_poses_in_gtsam_local_tangent():
    """Monte Carlo at a large rotation (34 deg yaw, 17 deg roll-about-z, 11 deg pitch) with an
    anisotropic, correlated Sigma_xz: draw the Euler angles and the frame-k translation from the
    model the covariance states, express each sampled pose as T_est * Exp(xi) (GTSAM Logmap)
    and compare the sample covariance of xi with pose_covariance. A translation block rotated
    the wrong way (R S R^T), or rotation in the first frame, fails by far more than the 5 %
    allowed (whitened sample covariance within 0.05 of I; sampling error ~0.02 at n = 20000)."""
    import gtsam

    rng = np.random.default_rng(7)
    e = np.array([0.3, 0.6, 0.2])                     # (e_z, e_y, e_x) rad
    head = np.array([0.3, 0.9, np.log(0.02), np.log(0.08), 0.8, -0.05])
    calib = Calibration(var_y=0.005 ** 2, var_euler=(4e-6, 2.5e-5, 1e-6), sxz_scale=1.0)
    R = euler_zyx_to_matrix(e)
    T_est = pose_from_xyz_euler(np.array([head[0], head[5], head[1]]), e)
    cov = pose_covariance(head, e, R, calib)
    n = 20000
    de = rng.standard_normal((n, 3)) * np.sqrt(calib.var_euler)
    S_t = np.zeros((3, 3))
    S_t[np.ix_([0, 2], [0, 2])] = xz_covariance(head)
    S_t[1, 1] = calib.var_y
    dt = rng.standard_normal((n, 3)) @ np.linalg.cholesky(S_t).T   # frame-k translation errors
    xi = np.empty((n, 6))
    inv_est = np.linalg.inv(T_est)
    for i in range(n):
        T = pose_from_xyz_euler(T_est[:3, 3] + dt[i], e + de[i])
        xi[i] = gtsam.Pose3.Logmap(gtsam.Pose3(inv_est @ T))
    np.testing.assert_allclose(_whitened(cov, xi), np.eye(6), atol=0.05)
    # the wrong frames are told apart by this test
    wrong = cov.copy()
    wrong[3:, 3:] = R @ S_t @ R.T
    assert np.abs(_whitened(wrong, xi) - np.eye(6)).max() > 0.5
