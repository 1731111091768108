"""Two-view geometry: five-point essential step, triangulation, metric relative pose."""
import numpy as np
import pytest

from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.geometry.se3 import make_pose, rot_x, rot_y, rotation_angle
from hybrid_vo.geometry.two_view import essential_step, relative_from_essential, triangulate

KITTI_621x188 = Intrinsics(718.856, 718.856, 607.19, 185.22, 1241, 376).scaled(621, 188)


def _project(X, K):
    x = X @ K.T
    return x[:, :2] / x[:, 2:]


def test_essential_step_recovers_rotation_and_direction():
    rng = np.random.default_rng(1)
    K = KITTI_621x188.K
    X0 = np.column_stack([rng.uniform(-8, 8, 400), rng.uniform(-2, 1.7, 400),
                          rng.uniform(5, 40, 400)])
    R = rot_y(0.02) @ rot_x(0.005)
    t = np.array([0.05, 0.01, -1.0])  # X1 = R X0 + t: the camera moves forward ~1 m
    X1 = X0 @ R.T + t
    p0 = _project(X0, K) + rng.normal(0, 0.2, (400, 2))
    p1 = _project(X1, K) + rng.normal(0, 0.2, (400, 2))
    p1[:40] += rng.uniform(-20, 20, (40, 2))  # gross outliers
    est = essential_step(p0, p1, K, thresh_px=1.0)
    assert est is not None
    assert np.degrees(rotation_angle(est.R.T @ R)) < 0.1
    assert est.t @ (t / np.linalg.norm(t)) > 0.9995
    assert est.inliers[:40].mean() < 0.3 and est.inliers[40:].mean() > 0.9
    # triangulation with the unit baseline gives the points scaled by 1/|t|
    Xt, par = triangulate(p0[40:], p1[40:], K, est.R, est.t)
    ratio = np.median(Xt[:, 2] / X0[40:, 2])
    assert ratio == pytest.approx(1 / np.linalg.norm(t), rel=0.03)
    # and the metric relative pose inverts X1 = R X0 + t
    T = relative_from_essential(R, t / np.linalg.norm(t), np.linalg.norm(t))
    np.testing.assert_allclose(T @ make_pose(R, t), np.eye(4), atol=1e-12)


def test_essential_step_fails_cleanly_on_too_few_matches():
    K = KITTI_621x188.K
    assert essential_step(np.zeros((4, 2)), np.ones((4, 2)), K) is None


def test_sampson_distance_is_zero_on_the_epipolar_geometry_and_measures_offsets():
    from hybrid_vo.geometry.two_view import sampson_distance

    rng = np.random.default_rng(2)
    K = KITTI_621x188.K
    X0 = np.column_stack([rng.uniform(-8, 8, 50), rng.uniform(-2, 1.7, 50), rng.uniform(5, 40, 50)])
    T10 = make_pose(rot_y(0.02), np.array([0.05, 0.01, -1.0]))   # X1 = R X0 + t
    X1 = X0 @ T10[:3, :3].T + T10[:3, 3]
    p0, p1 = _project(X0, K), _project(X1, K)
    T_rel = np.linalg.inv(T10)
    assert np.max(sampson_distance(T_rel, p0, p1, K)) < 1e-6
    # scale-free: a longer baseline along the same direction gives the same geometry
    T_long = T_rel.copy()
    T_long[:3, 3] *= 3.0
    assert np.max(sampson_distance(T_long, p0, p1, K)) < 1e-6
    # a 2 px shift across the epipolar lines shows up as a distance of up to 2 px
    d = sampson_distance(T_rel, p0, p1 + np.array([0.0, 2.0]), K)
    assert np.all(d <= 2.0 + 1e-6) and np.median(d) > 0.3
