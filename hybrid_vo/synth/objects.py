"""The objects along the street: building blocks by district, street-light poles and sign
posts, trees, hedges and fences, parked cars (and the car mesh the moving cars share), each
placed only on a free footprint clear of the road."""
from __future__ import annotations

import numpy as np

from hybrid_vo.synth.mesh import CAR_BODY, CAR_GLASS, FACADE, FOLIAGE, POLE, ROOF, SIGN, TRUNK, TYRE, Mesh, MeshParts
from hybrid_vo.synth.street import KERB_HEIGHT_M, Street


def car_mesh(rng: np.random.Generator, objrand: float) -> tuple[Mesh, float, float]:
    """A simple car (body, cabin, 4 wheels) in its own frame; returns (mesh, length, width)."""
    parts = MeshParts()
    L = rng.uniform(3.8, 4.8)
    W = rng.uniform(1.7, 1.9)
    colours = np.array([[0.6, 0.6, 0.62], [0.05, 0.05, 0.06], [0.7, 0.05, 0.04], [0.1, 0.15, 0.4],
                        [0.8, 0.8, 0.78], [0.25, 0.3, 0.28], [0.5, 0.35, 0.15]])
    col = colours[rng.integers(len(colours))] * rng.uniform(0.8, 1.1)
    body = np.eye(4)
    body[1, 3] = -0.3
    parts.box(body, (W, 0.75, L), CAR_BODY, col, objrand)
    cabin = np.eye(4)
    cabin[1, 3] = -1.05
    cabin[2, 3] = -0.2
    parts.box(cabin, (W * 0.9, rng.uniform(0.45, 0.6), L * 0.5), CAR_GLASS, col, objrand,
              mats_per_face=[CAR_GLASS, CAR_GLASS, CAR_GLASS, CAR_GLASS, CAR_BODY, CAR_BODY])
    for sxw in (-1, 1):
        for szw in (-1, 1):
            wh = np.eye(4)
            wh[:3, 3] = (sxw * (W / 2 - 0.12), 0.0, szw * (L / 2 - 0.8))
            parts.box(wh, (0.26, 0.62, 0.62), TYRE, (0.03, 0.03, 0.03), objrand)
    return parts.finish(), L, W


def districts(rng: np.random.Generator, s_min: float, s_max: float):
    """District of each stretch of ~150-300 m from s_min to s_max (arc length, m): returns
    district_at(s) -> "town" | "residential" | "open" (dense town twice as likely as open)."""
    district_edges = [s_min]
    while district_edges[-1] < s_max:
        district_edges.append(district_edges[-1] + rng.uniform(150.0, 300.0))
    district = rng.choice(["town", "town", "residential", "residential", "open"], size=len(district_edges))

    def district_at(s):
        return district[min(np.searchsorted(district_edges, s, side="right") - 1, len(district) - 1)]

    return district_at


def _building_shape(rng: np.random.Generator, kind: str) -> tuple:
    """(frontage, gap to the next, setback from the pavement, height, depth), metres, of a
    building in a district of ``kind``."""
    if kind == "town":
        frontage, gap = rng.uniform(8, 28), rng.uniform(0.0, 3.0) * (rng.random() < 0.5)
        setback, height, depth = rng.uniform(0.0, 2.0), rng.uniform(7, 22), rng.uniform(10, 16)
    elif kind == "residential":
        frontage, gap = rng.uniform(7, 14), rng.uniform(3, 10)
        setback, height, depth = rng.uniform(3.0, 9.0), rng.uniform(4.5, 9), rng.uniform(7, 11)
    else:
        frontage, gap = rng.uniform(8, 20), rng.uniform(30, 90)
        setback, height, depth = rng.uniform(8, 25), rng.uniform(4, 10), rng.uniform(8, 15)
    return frontage, gap, setback, height, depth


def buildings(street: Street, rng: np.random.Generator, side: int) -> None:
    """Building blocks along ``side`` behind the pavement: a box sunk 3 m into the ground (to sit
    on slopes), outside town mostly with a pitched roof whose ridge runs along the street."""
    cl, parts = street.cl, street.parts
    edge, pw = street.edge(side), street.pw
    s_max = cl.s[-1]
    s = cl.s[0] + rng.uniform(0, 5)
    while s < s_max:
        kind = street.district_at(s)
        frontage, gap, setback, height, depth = _building_shape(rng, kind)
        sc = s + frontage / 2
        lat = side * (edge + pw + setback + depth / 2)
        if sc < s_max:
            T = cl.frame_at(sc, lat)
            if street.place(T, depth, frontage, edge + pw - 0.2):  # x lateral, z along
                T2 = T.copy()
                T2[:3, 3] += 3.0 * T[:3, 1]  # sink 3 m to sit on slopes
                hue = rng.random()
                base = _facade_colour(rng)
                parts.box(T2, (depth, height + 3.0, frontage), FACADE, base, hue,
                          mats_per_face=[FACADE, FACADE, FACADE, FACADE, ROOF, ROOF], bottom=False, v0=-3.0)
                if kind != "town" and rng.random() < 0.7:  # pitched roof, ridge along the street
                    Tr = T.copy()
                    Tr[:3, 3] += -height * T[:3, 1]
                    parts.gable_roof(Tr, depth + 0.6, frontage + 0.6, rng.uniform(2.0, 4.0),
                                     _roof_colour(rng), rng.random())
        s += frontage + gap


def poles(street: Street, rng: np.random.Generator, side: int) -> None:
    """Street-light poles (5-8 m) every 18-40 m on the pavement 0.5 m from the kerb, some with
    a 0.7 m sign panel at 2.2 m."""
    cl, parts = street.cl, street.parts
    edge = street.edge(side)
    s = cl.s[0] + rng.uniform(0, 20)
    while s < cl.s[-1]:
        T = cl.frame_at(s, side * (edge + 0.5), KERB_HEIGHT_M)
        if street.place(T, 0.3, 0.3, edge + 0.2):
            hgt = rng.uniform(5.0, 8.0)
            parts.box(T, (0.16, hgt, 0.16), POLE, (0.35, 0.36, 0.38), rng.random())
            if rng.random() < 0.4:  # sign panel
                Tp = T.copy()
                Tp[:3, 3] += -2.2 * T[:3, 1] + side * -0.1 * T[:3, 0]
                Tp[:3, :3] = T[:3, :3]
                parts.box(Tp, (0.7, 0.7, 0.04), SIGN, _sign_colour(rng), rng.random())
        s += rng.uniform(18.0, 40.0)


def trees(street: Street, rng: np.random.Generator, side: int) -> None:
    """Trees every 6-18 m on the pavement (in the open also up to 6 m further out), half of
    them left out in town: a trunk with an ellipsoid crown, or outside town now and then a
    conifer (trunk and cone)."""
    cl, parts = street.cl, street.parts
    edge, pw = street.edge(side), street.pw
    s = cl.s[0] + rng.uniform(0, 10)
    while s < cl.s[-1]:
        kind = street.district_at(s)
        if kind == "town" and rng.random() < 0.5:
            s += rng.uniform(10, 30)
            continue
        lat = side * (edge + pw * rng.uniform(0.55, 0.9) + (rng.uniform(0, 6) if kind == "open" else 0))
        T = cl.frame_at(s, lat, KERB_HEIGHT_M)
        if street.place(T, 0.5, 0.5, edge + 0.5):
            green = np.array([0.1, 0.22, 0.05]) * rng.uniform(0.7, 1.3, size=3)
            if kind != "town" and rng.random() < 0.3:  # conifer
                trunk_h = rng.uniform(0.6, 1.2)
                parts.box(T, (0.25, trunk_h + 0.5, 0.25), TRUNK, (0.2, 0.13, 0.07), rng.random())
                Tc = T.copy()
                Tc[:3, 3] += -trunk_h * T[:3, 1]
                parts.cone(Tc, rng.uniform(1.0, 2.0), rng.uniform(4.0, 9.0), FOLIAGE, green * 0.7, rng.random())
            else:
                trunk_h = rng.uniform(1.8, 3.0)
                parts.box(T, (0.3, trunk_h + 0.5, 0.3), TRUNK, (0.2, 0.13, 0.07), rng.random())
                r = rng.uniform(1.2, 2.6)
                ctr = T[:3, 3] + (-(trunk_h + r * 0.8)) * T[:3, 1]
                parts.ellipsoid(ctr, (r, r * rng.uniform(0.8, 1.3), r), FOLIAGE, green, rng.random())
        s += rng.uniform(6.0, 18.0)


def hedges_and_fences(street: Street, rng: np.random.Generator, side: int) -> None:
    """Hedges (0.7-1.6 m high) or wooden fences (posts every 2 m, two rails) 4-20 m long along
    the back of the pavement, in residential and open districts only."""
    cl, parts = street.cl, street.parts
    edge, pw = street.edge(side), street.pw
    s = cl.s[0] + rng.uniform(0, 10)
    while s < cl.s[-1]:
        kind = street.district_at(s)
        length = rng.uniform(4.0, 20.0)
        if kind == "town" or rng.random() < 0.4:
            s += length + rng.uniform(2, 15)
            continue
        T = cl.frame_at(s + length / 2, side * (edge + pw + 0.4), KERB_HEIGHT_M)
        if street.place(T, 0.7, length, edge + pw - 0.1):
            if rng.random() < 0.6:
                parts.box(T, (0.7, rng.uniform(0.7, 1.6), length), FOLIAGE,
                          np.array([0.08, 0.18, 0.04]) * rng.uniform(0.7, 1.3, size=3), rng.random())
            else:  # fence: posts and two rails
                col = np.array([0.45, 0.35, 0.25]) * rng.uniform(0.6, 1.3)
                hgt = rng.uniform(0.8, 1.3)
                for z in np.arange(-length / 2, length / 2 + 1e-6, 2.0):
                    Tp = T.copy()
                    Tp[:3, 3] += z * T[:3, 2]
                    parts.box(Tp, (0.08, hgt, 0.08), POLE, col, rng.random())
                for y in (0.35 * hgt, 0.85 * hgt):
                    Tr = T.copy()
                    Tr[:3, 3] += -y * T[:3, 1]
                    parts.box(Tr, (0.04, 0.1, length), POLE, col, rng.random())
        s += length + rng.uniform(2, 15)


def parked_cars(street: Street, rng: np.random.Generator, side: int) -> None:
    """Cars in the parking strip of ``side`` with gaps of 0.6-3 m (a quarter of the places
    empty); on the left some face the other way."""
    cl, parts = street.cl, street.parts
    edge = street.edge(side)
    s = cl.s[0] + rng.uniform(0, 10)
    while s < cl.s[-1]:
        if rng.random() < 0.25:
            s += rng.uniform(5, 25)
            continue
        mesh, L, W = car_mesh(rng, rng.random())
        T = cl.frame_at(s, side * (edge - 0.3 - street.style.parking / 2))
        if rng.random() < 0.5 and side < 0:  # some park facing the other way
            T[:3, 0] *= -1
            T[:3, 2] *= -1
        if street.place(T, W, L, 1.6 + W / 2):
            V = mesh.vertices @ T[:3, :3].T + T[:3, 3]
            parts.add(V, mesh.uv, mesh.triangles, mesh.material, mesh.albedo, mesh.objrand)
        s += L + rng.uniform(0.6, 3.0)


def _facade_colour(rng) -> np.ndarray:
    palette = np.array([[0.55, 0.5, 0.42], [0.6, 0.35, 0.25], [0.7, 0.68, 0.6], [0.45, 0.45, 0.47],
                        [0.75, 0.65, 0.45], [0.5, 0.3, 0.2], [0.62, 0.6, 0.55], [0.35, 0.38, 0.42]])
    return palette[rng.integers(len(palette))] * rng.uniform(0.75, 1.1, size=3)


def _roof_colour(rng) -> np.ndarray:
    palette = np.array([[0.45, 0.15, 0.1], [0.3, 0.3, 0.32], [0.5, 0.25, 0.15], [0.2, 0.2, 0.22]])
    return palette[rng.integers(len(palette))] * rng.uniform(0.8, 1.15, size=3)


def _sign_colour(rng) -> np.ndarray:
    palette = np.array([[0.05, 0.15, 0.6], [0.75, 0.05, 0.05], [0.8, 0.7, 0.1], [0.8, 0.8, 0.8]])
    return palette[rng.integers(len(palette))]
