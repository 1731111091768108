"""The sliding window of the occupancy map (issue 14.7) and the numpy octree streams."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from bt_reader import read_bt_counts
from hybrid_vo.mapping.io import read_octree, write_octree
from hybrid_vo.mapping.occupancy import OccupancyConfig, OccupancyMap
from hybrid_vo.mapping.octree_stream import decode_ot, encode_ot

# small tiles (0.2 m * 2^4 = 3.2 m) and short rays, so a 40 m drive leaves many tiles behind
CFG = OccupancyConfig(resolution=0.2, occupancy_threshold=0.75, tile_depth=12, window_margin=2.0, prune_every=3)


def corridor_scan(z_cam: float, rng: np.random.Generator, n: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """Points on two walls (x = +-3 m) and a floor (y = 1.5 m) of a corridor, within 6 m ahead."""
    z = z_cam + rng.uniform(0.5, 6.0, n)
    side = rng.integers(0, 3, n)
    x = np.where(side == 0, -3.0, np.where(side == 1, 3.0, rng.uniform(-3, 3, n)))
    y = np.where(side == 2, 1.5, rng.uniform(-1.0, 1.5, n))
    cols = np.stack([(z * 10) % 255, (x + 3) * 40, np.full(n, 90.0)], -1).astype(np.uint8)
    return np.stack([x, y, z], -1), cols


def drive(cfg: OccupancyConfig, zs) -> OccupancyMap:
    rng = np.random.default_rng(3)
    m = OccupancyMap(cfg)
    for z in zs:
        pts, cols = corridor_scan(z, rng)
        m.insert_scan(pts, np.array([0.0, 0.0, z]), cols)
    return m


def full_res(m: OccupancyMap) -> dict:
    k, p, c = m.leaves(0.5, with_colors=True)
    order = np.lexsort(k.T)
    return {"keys": k[order], "p": p[order], "cols": c[order]}


@pytest.mark.parametrize("back", [False, True], ids=["straight", "out_and_back"])
def test_windowed_map_equals_one_tree(back, tmp_path):
    zs = list(np.arange(0.0, 40.0, 0.8))
    if back:                                   # a revisit: drive back over the first tiles
        zs += zs[::-1]
    one = drive(replace(CFG, window=False), zs)
    win = drive(CFG, zs)
    assert win.n_finalised > 3                 # tiles were cut out of the live tree ...
    assert (win.n_reloaded > 0) == back        # ... and reloaded on the way back
    assert win.tree.size() < one.tree.size()
    a, b = full_res(one), full_res(win)
    assert len(a["keys"]) > 1000
    np.testing.assert_array_equal(a["keys"], b["keys"])
    np.testing.assert_array_equal(a["p"], b["p"])
    np.testing.assert_array_equal(a["cols"], b["cols"])
    # free space too (all leaves, at full resolution)
    ka, pa = one.leaves()
    kb, pb = win.leaves()
    oa, ob = np.lexsort(ka.T), np.lexsort(kb.T)
    np.testing.assert_array_equal(ka[oa], kb[ob])
    np.testing.assert_array_equal(pa[oa], pb[ob])
    # the files of the whole map hold what the map reports
    occ = len(win.occupied_voxels()[0])
    bt = write_octree(win.export_tree(), tmp_path / "map.bt")
    assert read_bt_counts(bt)["occupied"] == occ
    r = OccupancyMap(CFG)
    r.tree = read_octree(write_octree(win.export_tree(), tmp_path / "map.ot"))
    assert len(r.occupied_voxels()[0]) == occ
    probe = a["keys"][:: max(1, len(a["keys"]) // 50)]
    centres = one.centers_of(probe)
    np.testing.assert_allclose(win.occupancy_at(centres), one.occupancy_at(centres))


def test_a_clip_that_fits_the_window_is_never_cut():
    zs = np.arange(0.0, 4.0, 0.8)
    m = drive(replace(CFG, tile_depth=8), zs)   # 51.2 m tiles: nothing is ever far enough
    assert m.n_finalised == 0 and m.export_tree() is m.tree


def test_ot_stream_decodes_like_the_leaf_iterator_and_encodes_back():
    m = drive(replace(CFG, window=False), np.arange(0.0, 6.0, 0.8))
    tree = m.tree
    data = tree.write()
    L = decode_ot(data)
    ref = [(it.getSize(), *it.getCoordinate(), it.current_node.getLogOdds(), *it.getColor())
           for it in tree.begin_leafs()]
    ref = np.array(ref)
    assert len(L) == len(ref) > 1000
    res = tree.getResolution()
    np.testing.assert_allclose(res * 2.0 ** (16 - L.depth), ref[:, 0])
    centre = (L.keys - 32768 + np.where(L.depth[:, None] == 16, 0.5, 0.0)) * res
    np.testing.assert_allclose(centre, ref[:, 1:4], atol=1e-5)
    np.testing.assert_array_equal(L.logodds, ref[:, 4].astype(np.float32))
    np.testing.assert_array_equal(L.colors, ref[:, 5:8])
    # encoded back: the same nodes, log-odds and child flags (inner colours are recomputed)
    out = encode_ot(L, res)
    a = np.frombuffer(data[data.index(b"\ndata\n") + 6:], np.uint8).reshape(-1, 8)
    b = np.frombuffer(out[out.index(b"\ndata\n") + 6:], np.uint8).reshape(-1, 8)
    assert a.shape == b.shape
    np.testing.assert_array_equal(a[:, [0, 1, 2, 3, 7]], b[:, [0, 1, 2, 3, 7]])
    leafrec = np.asarray(a[:, 7] == 0)
    np.testing.assert_array_equal(a[leafrec], b[leafrec])


def test_tsdf_window_keeps_the_surface_of_one_grid_with_a_bounded_grid():
    from hybrid_vo.mapping.metrics import nearest_distances
    from hybrid_vo.mapping.tsdf import TSDFConfig, TSDFMap
    from map_scene import INTR, forward_poses, render_depth

    cfg = TSDFConfig(voxel_size=0.1, min_weight=2.0, depth_max=12.0, initial_blocks=200,
                     window_margin=1.0, window_every=2, outlier_neighbors=0)
    maps = {w: TSDFMap(replace(cfg, window=w)) for w in (False, True)}
    for T in forward_poses(60, step=0.5):      # 30 m down the street (and past its wall)
        d = render_depth(T)
        for m in maps.values():
            m.integrate(d, INTR, T)
    one, win = maps[False], maps[True]
    assert win.n_blocks_finalised > 50 and win.num_blocks() < one.num_blocks()
    a, _ = one.extract_points()
    b, _ = win.extract_points()
    assert len(a) > 1000
    # the same surface: every point of one grid is in the windowed one and back (a few
    # triangles at the cuts are duplicated); a stale re-used block would add far-off points
    assert np.mean(nearest_distances(a, b) < 0.01) > 0.999
    assert np.mean(nearest_distances(b, a) < 0.01) > 0.995
    assert len(b) < 1.05 * len(a)
    with pytest.raises(Exception, match="min_weight"):
        win.extract_mesh(3.0)
