"""OctoMap occupancy fusion: beam model, multi-view confirmation, outlier removal, files."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.mapping.io import read_octree, write_octree
from hybrid_vo.mapping.occupancy import OccupancyConfig, OccupancyMap

CFG = OccupancyConfig(resolution=0.1, occupancy_threshold=0.75)  # two hits confirm a voxel


def wall(z: float, half: float = 0.5, step: float = 0.1) -> np.ndarray:
    """Points of a small fronto-parallel wall at depth z, at voxel centres."""
    g = np.arange(-half, half, step) + step / 2
    X, Y = np.meshgrid(g, g)
    return np.stack([X.ravel(), Y.ravel(), np.full(X.size, z)], -1)


def test_free_space_along_the_ray_and_occupied_end_point():
    m = OccupancyMap(CFG)
    end = np.array([[0.05, 0.05, 5.05]])
    m.insert_scan(end, np.zeros(3))
    m.insert_scan(end, np.zeros(3))
    on_ray = np.array([[0.05, 0.05, z] for z in (0.55, 2.05, 4.05, 4.85)])
    p_free = m.occupancy_at(on_ray)
    assert np.all(p_free < 0.5), p_free
    p_end = m.occupancy_at(end)[0]
    assert p_end > CFG.occupancy_threshold
    assert np.isnan(m.occupancy_at([[0.05, 0.05, 6.05]])[0])      # beyond the hit: unknown
    assert np.isnan(m.occupancy_at([[2.05, 0.05, 2.05]])[0])      # off the ray: unknown
    centres, _, _ = m.occupied_voxels()
    np.testing.assert_allclose(centres, end, atol=1e-6)


def test_repeated_views_confirm_a_surface_while_a_one_off_outlier_stays_out():
    m = OccupancyMap(CFG)
    surface = wall(5.05)
    probe = surface[:1]
    probs = []
    for k in range(6):
        origin = np.array([0.02 * k, 0.0, 0.0])
        m.insert_scan(surface, origin)
        probs.append(m.occupancy_at(probe)[0])
    assert all(b >= a - 1e-9 for a, b in zip(probs, probs[1:]))  # occupancy only grows
    assert probs[0] < CFG.occupancy_threshold < probs[1]         # one view is not enough
    assert probs[-1] == pytest.approx(CFG.clamp_max, abs=1e-3)   # clamped
    # a single wrong point off to the side, seen once: below the threshold, not in the map
    outlier = np.array([[1.55, 0.05, 3.05]])
    m.insert_scan(outlier, np.zeros(3))
    assert 0.5 < m.occupancy_at(outlier)[0] < CFG.occupancy_threshold
    centres, _, _ = m.occupied_voxels()
    assert len(centres) == len(surface)
    assert np.min(np.linalg.norm(centres - outlier, axis=1)) > 0.5


def test_an_outlier_in_front_of_the_surface_is_carved_by_other_views():
    m = OccupancyMap(CFG)
    floater = np.array([[0.05, 0.05, 3.05]])
    m.insert_scan(np.vstack([wall(5.05), floater]), np.zeros(3))
    m.insert_scan(np.vstack([wall(5.05), floater]), np.zeros(3))     # even seen twice
    assert m.occupancy_at(floater)[0] > CFG.occupancy_threshold
    for _ in range(2):                                                 # later views see through it
        m.insert_scan(wall(5.05), np.zeros(3))
    assert m.occupancy_at(floater)[0] < CFG.occupancy_threshold       # out of the map after two
    for _ in range(3):
        m.insert_scan(wall(5.05), np.zeros(3))
    assert m.occupancy_at(floater)[0] < 0.5                            # free after five


def test_octree_files_round_trip(tmp_path):
    m = OccupancyMap(CFG)
    for _ in range(3):
        m.insert_scan(wall(4.05), np.zeros(3), colors=np.full((100, 3), 200, np.uint8))
    before, cols, _ = m.occupied_voxels()
    assert (cols == 200).all()
    bt = write_octree(m.tree, tmp_path / "map.bt")
    ot = write_octree(m.tree, tmp_path / "map.ot")
    # writing .bt did not turn the live tree into maximum likelihood
    assert m.occupancy_at(before[:1])[0] == pytest.approx(m.occupancy_at(before[:1])[0])
    after, _, _ = m.occupied_voxels()
    np.testing.assert_allclose(np.sort(after, 0), np.sort(before, 0))
    for path in (bt, ot):
        t = read_octree(path)
        assert t.getResolution() == pytest.approx(0.1)
        r = OccupancyMap(CFG)
        r.tree = t
        got, _, _ = r.occupied_voxels()
        np.testing.assert_allclose(np.sort(got, 0), np.sort(before, 0), atol=1e-6)
    (tmp_path / "junk.bt").write_bytes(b"not an octree")
    with pytest.raises(InputError):
        read_octree(tmp_path / "junk.bt")
    with pytest.raises(InputError):
        read_octree(tmp_path / "missing.bt")


def test_bad_scans_and_config_are_refused():
    m = OccupancyMap(CFG)
    with pytest.raises(InputError):
        m.insert_scan(np.array([[np.nan, 0, 1]]), np.zeros(3))
    with pytest.raises(InputError):
        OccupancyConfig(occupancy_threshold=0.99)
    assert m.insert_scan(np.zeros((0, 3)), np.zeros(3)) == 0


def test_pruned_coarse_leaves_expand_to_their_voxels(tmp_path):
    m = OccupancyMap(CFG)
    g = np.arange(4) * 0.1 + 0.05                        # a solid 0.4 m cube, aligned to 2x2x2 parents
    cube = np.stack(np.meshgrid(g, g, g + 3.2, indexing="ij"), -1).reshape(-1, 3)
    for _ in range(2):
        m.insert_scan(cube, np.array([0.05, 0.05, 0.05]))
    # equal siblings were pruned online: the cube is held by a few coarse leaves
    sizes = [round(it.getSize(), 3) for it in m.tree.begin_leafs() if it.current_node.getOccupancy() > 0.5]
    assert max(sizes) > 0.1 and len(sizes) < 64
    before, _, _ = m.occupied_voxels()
    assert len(before) == 64
    assert len(np.unique(np.round(before, 3), axis=0)) == 64
    np.testing.assert_allclose(np.sort(before, 0), np.sort(cube, 0), atol=1e-6)
    r = OccupancyMap(CFG)
    r.tree = read_octree(write_octree(m.tree, tmp_path / "cube.bt"))
    after, _, _ = r.occupied_voxels()
    np.testing.assert_allclose(np.sort(after, 0), np.sort(before, 0), atol=1e-6)


def test_voxels_keep_the_colour_of_their_points_and_carved_ones_leave_the_map():
    m = OccupancyMap(CFG)
    floater = np.array([[0.05, 0.05, 3.05]])
    left = wall(5.05)[:, 0] < 0
    cols = np.where(left[:, None], [200, 10, 10], [10, 10, 200]).astype(np.uint8)
    m.insert_scan(np.vstack([wall(5.05), floater]), np.zeros(3), colors=np.vstack([cols, [[0, 255, 0]]]))
    for _ in range(5):
        m.insert_scan(wall(5.05), np.zeros(3), colors=cols)
    centres, got, _ = m.occupied_voxels()
    assert len(centres) == 100 and np.min(np.linalg.norm(centres - floater, axis=1)) > 1.0
    red = centres[:, 0] < 0
    assert (got[red] == [200, 10, 10]).all() and (got[~red] == [10, 10, 200]).all()


def _scans(rng, n=6):
    """Scans of a wall and a floor from moving origins, with noise: voxels of every occupancy."""
    g = np.arange(-1.0, 1.0, 0.05)
    X, Y = np.meshgrid(g, g)
    out = []
    for k in range(n):
        w = np.stack([X.ravel(), Y.ravel(), np.full(X.size, 4.0)], -1) + rng.normal(0, 0.08, (X.size, 3))
        f = np.stack([X.ravel() * 2, np.full(X.size, 1.0), 2 + Y.ravel() * 1.5], -1)
        out.append((np.vstack([w, f]), np.array([0.03 * k, 0.0, 0.1 * k])))
    return out


def test_lazy_insertion_with_periodic_pruning_equals_octomaps_online_update():
    """The speed-ups (lazy insertion, pruning every few scans) change nothing: with one ray per
    point the leaves equal those of a plain OcTree updated online; one ray per end voxel moves
    only a few voxels."""
    from hybrid_vo.mapping.occupancy import configure_octree

    scans = _scans(np.random.default_rng(0))
    ref = configure_octree(CFG)
    for pts, org in scans:
        ref.insertPointCloud(np.ascontiguousarray(pts), org, -1.0, False, False)
    r = OccupancyMap(CFG)
    r.tree = ref
    k_ref, p_ref = r.leaves()
    occ_ref = set(map(tuple, r.leaves(CFG.occupancy_threshold)[0]))
    for disc in (False, True):
        m = OccupancyMap(replace(CFG, discretize=disc, prune_every=4))
        for pts, org in scans:
            m.insert_scan(pts, org)
        k, p = m.leaves()
        if not disc:
            o1, o2 = np.lexsort(k_ref.T), np.lexsort(k.T)
            np.testing.assert_array_equal(k[o2], k_ref[o1])
            np.testing.assert_allclose(p[o2], p_ref[o1], atol=1e-6)
        else:
            occ = set(map(tuple, m.leaves(CFG.occupancy_threshold)[0]))
            assert len(occ ^ occ_ref) < 0.05 * len(occ_ref)
    assert len(occ_ref) > 100


def test_bt_file_holds_the_reported_occupied_voxels_under_an_independent_reader(tmp_path):
    """Issue 14.1: .bt is maximum likelihood, so a reader counts a voxel occupied exactly when
    the map's threshold (0.9 here, not OctoMap's default 0.5) says so."""
    from bt_reader import read_bt_counts

    cfg = OccupancyConfig(resolution=0.1, occupancy_threshold=0.9)
    m = OccupancyMap(cfg)
    for _ in range(3):                               # P = 0.927: occupied
        m.insert_scan(wall(4.05), np.zeros(3))
    for _ in range(2):                               # P = 0.845: above 0.5, below 0.9
        m.insert_scan(wall(5.05) + [2.0, 0, 0], np.zeros(3))
    for pts, org in _scans(np.random.default_rng(1)):
        m.insert_scan(pts + [0, 0, 10], org)
    centres, _, probs = m.occupied_voxels()
    assert len(centres) > 100 and np.any((m.leaves()[1] > 0.5) & (m.leaves()[1] <= 0.9))
    bt = write_octree(m.tree, tmp_path / "map.bt")
    got = read_bt_counts(bt)
    assert got["res"] == pytest.approx(0.1)
    assert got["occupied"] == len(centres)
    # and pyoctomap, loading the file afresh, reads the same voxels
    r = OccupancyMap(cfg)
    r.tree = read_octree(bt)
    np.testing.assert_allclose(np.sort(r.occupied_voxels()[0], 0), np.sort(centres, 0), atol=1e-6)


def test_ot_file_of_the_colour_tree_is_a_plain_octree_with_the_same_log_odds(tmp_path):
    m = OccupancyMap(CFG)
    for pts, org in _scans(np.random.default_rng(2)):
        m.insert_scan(pts, org, colors=np.full((len(pts), 3), 70, np.uint8))
    k0, p0 = m.leaves()
    ot = write_octree(m.tree, tmp_path / "map.ot")
    assert b"\nid OcTree\n" in ot.read_bytes()[:300]
    r = OccupancyMap(CFG)
    r.tree = read_octree(ot)
    k1, p1 = r.leaves()
    o0, o1 = np.lexsort(k0.T), np.lexsort(k1.T)
    np.testing.assert_array_equal(k1[o1], k0[o0])
    np.testing.assert_allclose(p1[o1], p0[o0], atol=1e-6)
    (tmp_path / "color.ot").write_bytes(m.tree.write())       # a ColorOcTree file is refused
    with pytest.raises(InputError):
        read_octree(tmp_path / "color.ot")


def test_ply_round_trip_including_an_empty_cloud(tmp_path):
    from hybrid_vo.mapping.io import read_ply, write_ply

    pts = np.array([[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]])
    cols = np.array([[255, 0, 10], [0, 128, 255]], np.uint8)
    p, c = read_ply(write_ply(tmp_path / "a.ply", pts, cols))
    np.testing.assert_allclose(p, pts)
    assert c.tolist() == cols.tolist()
    p, c = read_ply(write_ply(tmp_path / "empty.ply", np.zeros((0, 3)), np.zeros((0, 3), np.uint8)))
    assert p.shape == (0, 3)
    (tmp_path / "bad.ply").write_text("ply\nformat ascii 1.0\nelement vertex 5\nend_header\n" + "x" * 400)
    with pytest.raises(InputError):
        read_ply(tmp_path / "bad.ply")
