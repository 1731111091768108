"""Map building on the analytic scene: fusion versus single-view back-projection, metrics,
bounded raw cloud, preview image."""
from __future__ import annotations

import numpy as np

from hybrid_vo.mapping.map_builder import MapBuilder, MapConfig
from hybrid_vo.mapping.metrics import map_quality
from hybrid_vo.mapping.occupancy import OccupancyConfig
from hybrid_vo.mapping.points import DepthFilter
from hybrid_vo.mapping.tsdf import TSDFConfig
from map_scene import INTR, forward_poses, render_depth, surface_samples

# two views confirm a voxel (the defaults ask for three): the test sequences are short
CFG = MapConfig(filter=DepthFilter(max_depth=30.0),
                occupancy=OccupancyConfig(resolution=0.2, occupancy_threshold=0.75),
                tsdf=TSDFConfig(voxel_size=0.1, initial_blocks=500, min_weight=2.0), raw_voxel=0.02)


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
    cfg = MapConfig(use_occupancy=False, use_tsdf=False, raw_voxel=0.5, raw_compact_every=2)
    b = MapBuilder(cfg)
    T = forward_poses(1)[0]
    d = render_depth(T)
    for _ in range(6):
        b.add_frame(d, INTR, T)
    pts, _ = b.raw_points()
    occupied = np.unique(np.floor(pts / 0.5), axis=0)
    assert len(pts) == len(occupied)          # one point per 0.5 m voxel, whatever the frame count


def test_preview_png_is_written(tmp_path):
    from hybrid_vo.mapping.preview import save_preview

    import cv2

    poses = forward_poses(3)
    b = build(poses, render_depth, MapConfig(use_occupancy=False, use_tsdf=False))
    pts, cols = b.raw_points()
    p = save_preview(tmp_path / "preview.png", pts, cols, poses)
    img = cv2.imread(str(p))
    assert img is not None and img.shape[0] > 300 and img.shape[1] > 800
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 20   # not blank
