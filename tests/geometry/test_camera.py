import numpy as np

from hybrid_vo.geometry.camera import Intrinsics, backproject, project


def test_backproject_project_roundtrip_with_skew():
    intr = Intrinsics(fx=700.0, fy=690.0, cx=600.0, cy=180.0, width=1241, height=376, skew=3.0)
    rng = np.random.default_rng(0)
    depth = rng.uniform(2, 80, size=(376, 1241))
    pts = backproject(depth, intr)
    uv, z = project(pts, intr)
    np.testing.assert_allclose(z, depth)
    grid_u, grid_v = np.meshgrid(np.arange(1241), np.arange(376))
    np.testing.assert_allclose(uv[..., 0], grid_u, atol=1e-9)
    np.testing.assert_allclose(uv[..., 1], grid_v, atol=1e-9)


def test_scaled_intrinsics_keep_rays():
    # A 3D point projects to the same relative position after resizing the image.
    intr = Intrinsics(718.856, 718.856, 607.1928, 185.2157, 1241, 376)
    small = intr.scaled(320, 96)
    X = np.array([3.0, -1.0, 20.0])
    uv_full, _ = project(X, intr)
    uv_small, _ = project(X, small)
    s = np.array([320 / 1241, 96 / 376])
    np.testing.assert_allclose(uv_small, (uv_full + 0.5) * s - 0.5, atol=1e-9)
    assert small.size == (320, 96)
