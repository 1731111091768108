"""Procedural urban driving world laid along a camera trajectory (pure maths, no I/O).

The trajectory is resampled into a road centreline (1 m steps). Along it the world builds,
per sample, ribbons for the road (lane markings live in its texture), kerbs, pavements, a
grass verge and a wide "catcher" ground just below everything (so no ray escapes through a
seam), then objects: building blocks of varied frontage, height and setback, street-light
poles, sign posts, trees and parked cars. Where the path comes back near itself (loops,
junctions crossed twice) ribbons are clipped where another part of the path is closer, and
objects are rejected when they would stand on a road or overlap another object, so long
KITTI trajectories (4500 frames of sequence 00) stay consistent.

Geometry is a triangle soup with, per vertex, surface coordinates ``uv`` in metres and, per
triangle, a material id, a base albedo and a per-object random number; textures.py turns
those into colour. Moving cars (optional) have their own mesh and a pose per frame.

Frames: world = first camera-0 frame (x right, y down, z forward); "down" is +y.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_vo.synth.centreline import Centreline, make_centreline
from hybrid_vo.synth.mesh import Mesh, MeshParts
from hybrid_vo.synth.objects import buildings, car_mesh, districts, hedges_and_fences, parked_cars, poles, trees
from hybrid_vo.synth.street import (Street, WorldStyle, catcher_ground, crossings, draw_style, lateral_extents, road_edges,
                                    road_surfaces, terrain)
from hybrid_vo.synth.trajectory import CAMERA_HEIGHT_M, FRAME_RATE_HZ, sequence_rng


@dataclass
class MovingCar:
    """A car driving along the centreline: arc length s(t) = s0 + direction * speed * t."""

    mesh: Mesh            # in the car frame (x right, y down, z forward, origin on the ground)
    lateral_m: float      # offset from the camera path, + right
    direction: int        # +1 with the camera, -1 oncoming
    speed_mps: float
    s0_m: float


@dataclass
class World:
    """Static mesh, moving cars, centreline and style of one procedural world."""

    static: Mesh
    cars: list
    centreline: Centreline
    style: WorldStyle
    seed: int

    def car_pose(self, car: MovingCar, t: float) -> np.ndarray | None:
        """T_world_car at time t (s), or None when the car is off the modelled street."""
        s = car.s0_m + car.direction * car.speed_mps * t
        cl = self.centreline
        if s < cl.s[0] + 5 or s > cl.s[-1] - 5:
            return None
        T = cl.frame_at(s, car.lateral_m)
        if car.direction < 0:
            T[:3, 0] *= -1
            T[:3, 2] *= -1
        return T


def build_world(poses_cam0: np.ndarray, seed: int = 0, moving_cars: int = 0, seq: str = "00") -> World:
    """Procedural world along T_world_cam0 poses (N,4,4), deterministic in (poses, seed).

    The steps draw from one random stream in a fixed order (style, crossings, ground colours,
    districts, then per side buildings, poles, trees, hedges and fences, parked cars, and last
    the moving cars), so each step's draws depend on all before it."""
    from scipy.spatial import cKDTree

    rng = sequence_rng(seq, seed, "world")
    style = draw_style(rng)
    cl = make_centreline(poses_cam0[:, :3, 3])
    tree = cKDTree(cl.c[:, [0, 2]])
    left_edge, right_edge = road_edges(style)
    ext_r, ext_l = lateral_extents(cl, tree, max(-left_edge, right_edge) + style.pavement_width)
    street = Street(cl=cl, style=style, parts=MeshParts(), tree=tree,
                     gnd=cl.c + CAMERA_HEIGHT_M * cl.d,  # road surface under the camera path
                     left_edge=left_edge, right_edge=right_edge, ext_l=ext_l, ext_r=ext_r)
    style.crossings = crossings(cl, rng)
    road_surfaces(street, rng)
    catcher_ground(street)
    terrain(street.parts, street.gnd, tree)
    street.district_at = districts(rng, cl.s[0], cl.s[-1])
    for side in (+1, -1):
        buildings(street, rng, side)
        poles(street, rng, side)
        trees(street, rng, side)
        hedges_and_fences(street, rng, side)
        if style.parking > 0:
            parked_cars(street, rng, side)
    cars = _moving_cars(rng, poses_cam0, cl, style, moving_cars)
    return World(static=street.parts.finish(), cars=cars, centreline=cl, style=style, seed=seed)


def _moving_cars(rng: np.random.Generator, poses_cam0: np.ndarray, cl: Centreline, style: WorldStyle,
                 n_cars: int) -> list:
    """``n_cars`` MovingCar on the lanes left of the camera's (oncoming on two-lane roads and on
    the far half of four), 6-13 m/s, each passing the camera at a random time of the drive."""
    cars = []
    if n_cars <= 0:
        return cars
    t_end = len(poses_cam0) / FRAME_RATE_HZ
    cam_s = _camera_arclength(poses_cam0, cl)
    lanes_other = [-(j * style.lane_width) for j in range(1, style.n_lanes)]
    for _ in range(int(n_cars)):
        mesh, L, W = car_mesh(rng, rng.random())
        lateral = float(rng.choice(lanes_other))
        direction = -1 if (style.n_lanes == 2 or lateral <= -style.n_lanes / 2 * style.lane_width) else 1
        speed = float(rng.uniform(6.0, 13.0))
        t_pass = rng.uniform(0, t_end)
        s_pass = np.interp(t_pass, np.arange(len(cam_s)) / FRAME_RATE_HZ, cam_s)
        if direction > 0:
            s_pass += rng.uniform(8.0, 30.0)
        s0 = s_pass - direction * speed * t_pass
        cars.append(MovingCar(mesh, lateral, direction, speed, float(s0)))
    return cars


def _camera_arclength(poses, cl: Centreline) -> np.ndarray:
    from scipy.spatial import cKDTree

    idx = cKDTree(cl.c).query(poses[:, :3, 3])[1]
    return cl.s[idx]
