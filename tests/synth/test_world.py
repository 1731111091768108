"""The steps of synth/world.py's build_world: ribbon runs, lateral extents where the path comes
back near itself, object placement, and objects standing clear of the road."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from hybrid_vo.synth.centreline import make_centreline
from hybrid_vo.synth.mesh import FACADE, MeshParts
from hybrid_vo.synth.street import Street, draw_style, lateral_extents, road_edges, runs
from hybrid_vo.synth.world import build_world
from hybrid_vo.synth.trajectory import CAMERA_HEIGHT_M, sequence_rng

GAP_M = 25.0  # distance between the two legs of the hairpin


def hairpin_poses(leg_m: float = 200.0) -> np.ndarray:
    """(N,4,4) T_world_cam0 of a flat drive 1 m per frame along +z, a U-turn to the left and
    back along x = -GAP_M (camera frame: x right, y down, z forward)."""
    r = GAP_M / 2
    out = [(0.0, z) for z in np.arange(0.0, leg_m)]
    out += [(-r + r * np.cos(a), leg_m + r * np.sin(a)) for a in np.arange(0.0, np.pi, 1.0 / r)]
    out += [(-GAP_M, z) for z in np.arange(leg_m, 0.0, -1.0)]
    P = np.tile(np.eye(4), (len(out), 1, 1))
    P[:, 0, 3] = [p[0] for p in out]
    P[:, 2, 3] = [p[1] for p in out]
    return P


def straight_street(length_m: float = 120.0) -> Street:
    poses = np.tile(np.eye(4), (int(length_m), 1, 1))
    poses[:, 2, 3] = np.arange(length_m)
    cl = make_centreline(poses[:, :3, 3])
    style = draw_style(sequence_rng("00", 0, "world"))
    left, right = road_edges(style)
    full = np.full(len(cl.s), 40.0)
    return Street(cl=cl, style=style, parts=MeshParts(), tree=cKDTree(cl.c[:, [0, 2]]),
                   gnd=cl.c + CAMERA_HEIGHT_M * cl.d, left_edge=left, right_edge=right, ext_l=full, ext_r=full)


def test_runs_keep_consecutive_samples_and_drop_single_ones():
    mask = np.array([1, 1, 0, 1, 0, 0, 1, 1, 1, 0], bool)
    assert [r.tolist() for r in runs(mask)] == [[0, 1], [6, 7, 8]]
    assert runs(np.zeros(5, bool)) == []


def test_lateral_extent_stops_before_the_street_coming_back():
    cl = make_centreline(hairpin_poses()[:, :3, 3])
    tree = cKDTree(cl.c[:, [0, 2]])
    ext_r, ext_l = lateral_extents(cl, tree, 10.0)
    mid = np.flatnonzero((cl.s > 50) & (cl.s < 150))  # on the outbound leg, away from both ends
    # right (+x) is open country: the full 40 m; to the left the other leg is 25 m away, and the
    # ground stops where that leg is closer than the 10 m clearance: at 15 m
    assert np.all(ext_r[mid] == 40.0)
    assert np.all((ext_l[mid] >= 14.0) & (ext_l[mid] <= 15.5))
    # the inside of the U-turn (radius 12.5 m) folds over: the ground stops before its centre
    turn = np.flatnonzero(np.abs(cl.kappa) > 1 / 20)
    assert len(turn) > 20 and np.all(cl.kappa[turn] < 0)  # a left turn
    assert np.median(ext_l[turn]) < 12.5 and np.all(ext_r[turn] == 40.0)


def test_place_refuses_footprints_near_the_path_or_already_taken():
    st = straight_street()
    T = st.cl.frame_at(60.0, 10.0)
    assert st.place(T, 2.0, 2.0, 5.0)
    assert not st.place(T, 2.0, 2.0, 5.0)                       # taken
    assert not st.place(st.cl.frame_at(60.0, 10.5), 2.0, 2.0, 5.0)  # overlaps the first
    assert st.place(st.cl.frame_at(70.0, 10.0), 2.0, 2.0, 5.0)
    assert not st.place(st.cl.frame_at(80.0, 3.0), 2.0, 2.0, 5.0)   # 2 m from the path


@pytest.mark.parametrize("seed", [0, 5])
def test_buildings_stand_behind_the_pavement_of_both_legs(seed):
    poses = hairpin_poses()
    world = build_world(poses, seed=seed, seq="00")
    left, right = road_edges(world.style)
    m = world.static
    walls = np.unique(m.triangles[m.material == FACADE])
    assert len(walls) > 100
    tree = cKDTree(world.centreline.c[:, [0, 2]])
    d, _ = tree.query(m.vertices[walls][:, [0, 2]])
    # every wall corner is a footprint point, which must clear the road and the pavement of
    # whichever leg is nearer (0.2 m tolerance in build_world)
    assert d.min() >= min(right, -left) + world.style.pavement_width - 0.2 - 1e-6


def test_world_is_deterministic_in_seed():
    poses = hairpin_poses(80.0)
    a, b, c = (build_world(poses, seed=s, moving_cars=3, seq="00") for s in (1, 1, 2))
    assert np.array_equal(a.static.vertices, b.static.vertices)
    assert np.array_equal(a.static.albedo, b.static.albedo)
    assert [car.s0_m for car in a.cars] == [car.s0_m for car in b.cars] and len(a.cars) == 3
    assert a.static.n_triangles != c.static.n_triangles or not np.array_equal(a.static.vertices, c.static.vertices)
