import numpy as np
import pytest

from hybrid_vo.geometry import se3


def random_pose(rng):
    e = rng.uniform([-np.pi, -1.4, -np.pi], [np.pi, 1.4, np.pi])
    return se3.pose_from_xyz_euler(rng.normal(size=3), e), e


def test_euler_roundtrip_and_convention():
    rng = np.random.default_rng(0)
    for _ in range(50):
        T, e = random_pose(rng)
        np.testing.assert_allclose(se3.matrix_to_euler_zyx(T[:3, :3]), e, atol=1e-9)
    ez, ey, ex = 0.3, -0.2, 0.1
    R = se3.rot_z(ez) @ se3.rot_y(ey) @ se3.rot_x(ex)
    np.testing.assert_allclose(se3.euler_zyx_to_matrix(np.array([ez, ey, ex])), R, atol=1e-12)


def test_invert_relative_accumulate():
    rng = np.random.default_rng(1)
    poses = np.stack([random_pose(rng)[0] for _ in range(6)])
    np.testing.assert_allclose(se3.invert(poses[2]) @ poses[2], np.eye(4), atol=1e-12)
    rel = se3.relative_poses(poses)
    back = se3.accumulate(rel, poses[0])
    np.testing.assert_allclose(back, poses, atol=1e-9)


def test_so3_log_exp_roundtrip():
    rng = np.random.default_rng(2)
    for angle in [0.0, 1e-9, 0.5, 3.0, np.pi - 1e-7]:
        axis = rng.normal(size=3)
        w = angle * axis / np.linalg.norm(axis)
        R = se3.so3_exp(w)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(se3.so3_exp(se3.so3_log(R)), R, atol=1e-6)
        assert se3.rotation_angle(R) == pytest.approx(angle, abs=1e-6)


def test_conjugate_moves_cam0_poses_to_cam2():
    # cam2 sits 0.06 m right of cam0; a pure forward motion of cam0 is a pure forward motion
    # of cam2, a yaw about cam0 adds a lateral translation for cam2.
    T_0_2 = se3.make_pose(np.eye(3), [0.06, 0.0, 0.0])
    fwd = se3.make_pose(np.eye(3), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(se3.conjugate(fwd, T_0_2), fwd, atol=1e-12)
    yaw = se3.make_pose(se3.rot_y(0.5), [0.0, 0.0, 0.0])
    c = se3.conjugate(yaw, T_0_2)
    np.testing.assert_allclose(c[:3, :3], yaw[:3, :3], atol=1e-12)
    # cam2's centre in cam2_0 frame: inv(T02) @ yaw @ T02 @ 0
    expected = (se3.invert(T_0_2) @ yaw @ T_0_2 @ np.array([0, 0, 0, 1.0]))[:3]
    np.testing.assert_allclose(c[:3, 3], expected, atol=1e-12)
    assert abs(c[0, 3]) > 1e-3


def test_adjoint_maps_tangent_vectors():
    rng = np.random.default_rng(3)
    T, _ = random_pose(rng)
    xi = rng.normal(size=6) * 1e-4
    # T exp(xi) T^-1 == exp(Ad_T xi) to first order
    def exp6(x):
        E = np.eye(4)
        E[:3, :3] = se3.so3_exp(x[:3])
        E[:3, 3] = x[3:]
        return E
    lhs = T @ exp6(xi) @ se3.invert(T)
    rhs = exp6(se3.adjoint(T) @ xi)
    np.testing.assert_allclose(lhs, rhs, atol=1e-7)
