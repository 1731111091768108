"""Map building on the analytic scene: fusion versus single-view back-projection, metrics,
bounded raw cloud, preview image."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.mapping.map_builder import MapBuilder, MapConfig
from hybrid_vo.mapping.metrics import map_quality
from hybrid_vo.mapping.occupancy import OccupancyConfig
from hybrid_vo.mapping.points import DepthFilter
from hybrid_vo.mapping.tsdf import TSDFConfig
from map_scene import INTR, forward_poses, render_depth, surface_samples

# two views confirm a voxel (the defaults ask for three): the test sequences are short
CFG = MapConfig(filter=DepthFilter(max_depth=30.0),
                occupancy=OccupancyConfig(resolution=0.2, occupancy_threshold=0.75),
                tsdf=TSDFConfig(voxel_size=0.1, initial_blocks=500, min_weight=2.0), keep_raw=True,
                raw_voxel=0.02)


def corrupt(depth: np.ndarray, rng: np.random.Generator, n_blobs: int = 6, size: int = 8) -> np.ndarray:
    """Learned-depth-like errors: 0.5 % multiplicative noise plus smooth wrong patches (a
    region predicted 15-50 % too near, different in every frame), which the per-frame edge
    filter cannot see."""
    d = depth * (1 + 0.005 * rng.standard_normal(depth.shape))
    H, W = depth.shape
    for _ in range(n_blobs):
        v, u = rng.integers(0, H - size), rng.integers(0, W - size)
        d[v:v + size, u:u + size] *= rng.uniform(0.5, 0.85)
    return d.astype(np.float32)


def build(poses, depth_fn, cfg=CFG) -> MapBuilder:
    b = MapBuilder(cfg)
    for T in poses:
        b.add_frame(depth_fn(T), INTR, T)
    return b


def test_metrics_are_zero_for_identical_clouds_and_see_offsets():
    ref = surface_samples(0.2)
    q = map_quality(ref, ref, 0.2)
    assert q.accuracy_median == 0 and q.completeness_share == 1 and q.f_score == 1
    q = map_quality(ref + [0, 0.5, 0], ref, 0.2)
    assert q.accuracy_share < 0.6
    half = ref[ref[:, 2] < 10]
    q = map_quality(half, ref, 0.2)
    assert q.accuracy_share == 1 and q.completeness_share < 0.9


def test_fusion_of_exact_depth_is_accurate_and_complete():
    poses = forward_poses(4)
    b = build(poses, render_depth)
    surface = surface_samples(0.05)
    seen = np.concatenate([_dense_reference(T) for T in poses])   # the surface the cameras saw
    occ, occ_cols = b.occupancy_points()
    tsdf, _ = b.tsdf_points()
    assert occ_cols.shape == occ.shape
    q_occ, q_tsdf = map_quality(occ, surface, 0.2), map_quality(tsdf, surface, 0.2)
    # voxel centres of 0.2 m voxels lie up to 0.1 m (per axis) off the surface
    assert q_occ.accuracy_share > 0.97 and q_occ.accuracy_median < 0.11
    assert q_tsdf.accuracy_share > 0.97 and q_tsdf.accuracy_median < 0.02
    c_occ, c_tsdf = map_quality(occ, seen, 0.2), map_quality(tsdf, seen, 0.2)
    assert c_occ.completeness_share > 0.7 and c_tsdf.completeness_share > 0.7
    assert all(s.n_points > 0 and s.rss > 0 and s.occupancy_bytes > 0 for s in b.stats)


def _dense_reference(T):
    from hybrid_vo.mapping.points import frame_points

    return frame_points(render_depth(T), INTR, T, filt=DepthFilter(max_depth=30.0, max_rel_gradient=0,
                                                                     erode_px=0)).points


def test_multi_view_fusion_removes_outliers_of_noisy_depth():
    rng = np.random.default_rng(3)
    poses = forward_poses(8, step=0.3)
    b = build(poses, lambda T: corrupt(render_depth(T), rng))
    ref = surface_samples(0.05)
    raw, _ = b.raw_points()
    occ, _ = b.occupancy_points()
    tsdf, _ = b.tsdf_points()
    q_raw, q_occ, q_tsdf = (map_quality(p, ref, 0.2) for p in (raw, occ, tsdf))
    # single views keep the wild depths; occupancy (carving + confirmation) and TSDF
    # (averaging + min views + outlier removal) drop most of them
    assert q_raw.accuracy_share < 0.95
    assert q_occ.accuracy_share > q_raw.accuracy_share + 0.03
    assert q_tsdf.accuracy_share > q_raw.accuracy_share + 0.03


def test_raw_cloud_stays_bounded_by_its_voxel():
    cfg = MapConfig(use_occupancy=False, use_tsdf=False, keep_raw=True, raw_voxel=0.5, raw_compact_every=2)
    b = MapBuilder(cfg)
    T = forward_poses(1)[0]
    d = render_depth(T)
    for _ in range(6):
        b.add_frame(d, INTR, T)
    pts, _ = b.raw_points()
    occupied = np.unique(np.floor(pts / 0.5), axis=0)
    assert len(pts) == len(occupied)          # one point per 0.5 m voxel, whatever the frame count
    # the mean of every point that fell in the voxel, over all frames and merges
    from hybrid_vo.mapping.points import frame_points, voxel_downsample

    ref, _ = voxel_downsample(frame_points(d, INTR, T, filt=cfg.filter).points, None, 0.5)
    np.testing.assert_allclose(pts[np.lexsort(np.floor(pts / 0.5).T)], ref[np.lexsort(np.floor(ref / 0.5).T)], atol=1e-9)


def test_splat_draws_known_geometry_where_it_projects_and_background_elsewhere():
    from hybrid_vo.geometry.camera import Intrinsics
    from hybrid_vo.mapping.preview import splat

    intr = Intrinsics(100.0, 100.0, 49.5, 29.5, 100, 60)
    g = np.arange(-1.0, 1.0, 0.01)
    X, Y = np.meshgrid(g, g)
    far = np.stack([X.ravel(), Y.ravel(), np.full(X.size, 10.0)], -1)      # 2 m square at 10 m
    near = far[(far[:, 0] > 0) & (far[:, 1] > 0)] * [0.5, 0.5, 0.5]         # in front, lower right
    pts = np.vstack([far, near])
    cols = np.vstack([np.tile([255, 0, 0], (len(far), 1)), np.tile([0, 0, 255], (len(near), 1))]).astype(np.uint8)
    img = splat(pts, cols, np.eye(4), intr, point_px=1, background=(255, 255, 255))
    red, blue = (img == [255, 0, 0]).all(-1), (img == [0, 0, 255]).all(-1)
    white = (img == [255, 255, 255]).all(-1)
    # the square spans u, v = c +- 100 * 1 / 10 = +- 10 px; the near quarter covers its lower right
    assert red[21:29, 41:49].all() and blue[31:39, 51:59].all()
    assert not red[30:40, 50:60].any()                                    # hidden behind blue
    assert white[:18].all() and white[42:].all() and white[:, :38].all() and white[:, 62:].all()


def test_top_view_puts_heights_in_the_cells_of_the_points():
    from hybrid_vo.mapping.preview import top_view

    g = np.arange(0.0, 2.0, 0.05) + 0.01
    X, Z = np.meshgrid(g, g)
    low = np.stack([X.ravel(), np.full(X.size, 1.5), Z.ravel()], -1)         # ground, height -1.5
    post = np.array([[0.52, -2.0, 0.52]])                                   # height 2 at (0.5, 0.5)
    pts = np.vstack([low, post])
    grid, ext = top_view(pts, 0.5, -pts[:, 1], bounds=(-1.0, 3.0, -1.0, 3.0))
    assert grid.shape == (8, 8) and ext == (-1.0, 3.0, -1.0, 3.0)
    # row 0 = largest z: z in (0, 2) -> rows 2..5, x in (0, 2) -> cols 2..5
    assert np.isfinite(grid[2:6, 2:6]).all() and np.isnan(grid[:2]).all() and np.isnan(grid[:, 6:]).all()
    assert grid[4, 3] == pytest.approx(2.0)                                  # the highest point wins
    assert np.allclose(np.delete(grid[2:6, 2:6].ravel(), 2 * 4 + 1), -1.5)


def test_preview_png_shows_the_map_points(tmp_path):
    """The preview of a blue wall has blue pixels (perspective panel); the same preview
    without map points has none."""
    from hybrid_vo.mapping.preview import save_preview

    import cv2

    poses = forward_poses(3)
    g = np.arange(-4.0, 4.0, 0.05)
    X, Y = np.meshgrid(g, np.arange(-3.0, 1.5, 0.05))
    wall = np.stack([X.ravel(), Y.ravel(), np.full(X.size, 15.0)], -1)
    blue = np.tile([0, 0, 255], (len(wall), 1)).astype(np.uint8)
    counts = []
    for pts, cols in ((wall, blue), (np.zeros((0, 3)), np.zeros((0, 3), np.uint8))):
        p = save_preview(tmp_path / f"preview{len(pts)}.png", pts, cols, poses)
        img = cv2.imread(str(p))[..., ::-1].astype(int)
        assert img.shape[0] > 300 and img.shape[1] > 800
        counts.append(int(((np.abs(img - [0, 0, 255]) <= 8).all(-1)).sum()))
    assert counts[0] > 20000 and counts[1] == 0
