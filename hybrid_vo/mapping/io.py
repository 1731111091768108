"""Map files: OctoMap trees (.bt binary max-likelihood, .ot full probabilities) and PLY.

Writes are atomic (temporary name in the same folder, then rename), so an interrupted run
never leaves a torn map file.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


def _ot_header_end(data: bytes) -> int:
    """Offset just after the 'data' line of an OctoMap .ot stream."""
    i = data.find(b"\ndata\n")
    if i < 0:
        raise InputError("OctoMap wrote a tree stream without a 'data' line")
    return i + len(b"\ndata\n")


def color_ot_to_octree_ot(data: bytes) -> bytes:
    """Turn a ``ColorOcTree`` .ot stream into the ``OcTree`` .ot stream of the same tree (same
    nodes and log-odds, no colours), which every OctoMap reader opens.

    Both streams list the nodes in the same depth-first order, one record per node: the
    log-odds (float32) then, for a ColorOcTree, the colour (3 bytes), then one byte flagging
    which children follow. Dropping the 3 colour bytes of every record is the conversion."""
    head_end = _ot_header_end(data)
    header = data[:head_end].decode("ascii", "replace").splitlines()
    fields = dict(line.split(" ", 1) for line in header if " " in line and not line.startswith("#"))
    if fields.get("id") != "ColorOcTree":
        raise InputError(f"expected a ColorOcTree stream, got id {fields.get('id')!r}")
    n = int(fields["size"])
    body = np.frombuffer(data, np.uint8, offset=head_end)
    if len(body) != 8 * n:
        raise InputError(f"ColorOcTree stream holds {len(body)} bytes for {n} nodes (expected {8 * n})")
    rec = body.reshape(n, 8)[:, [0, 1, 2, 3, 7]]
    out_header = "".join(f"{line}\n" for line in header).replace("id ColorOcTree", "id OcTree")
    return out_header.encode("ascii") + rec.tobytes()


def _plain_octree(tree, scratch: Path):
    """A ``pyoctomap.OcTree`` holding the nodes of ``tree`` (an OcTree or ColorOcTree), read
    back from ``scratch`` (.ot) and given the same sensor model and occupancy threshold
    (a tree read from a file has OctoMap's defaults: threshold 0.5)."""
    import pyoctomap

    if hasattr(tree, "integrateNodeColor"):          # ColorOcTree: drop the colours
        data = tree.write()
        if not data:
            raise InputError("could not serialise the octree", scratch)
        scratch.write_bytes(color_ot_to_octree_ot(data))
    elif not tree.write(str(scratch)):
        raise InputError("could not write the octree", scratch)
    copy = pyoctomap.OcTree(float(tree.getResolution())).read(str(scratch))
    if copy is None:
        raise InputError("could not read back the octree", scratch)
    copy.setProbHit(tree.getProbHit())
    copy.setProbMiss(tree.getProbMiss())
    copy.setClampingThresMin(tree.getClampingThresMin())
    copy.setClampingThresMax(tree.getClampingThresMax())
    copy.setOccupancyThres(tree.getOccupancyThres())
    return copy


def write_octree(tree, path: str | Path) -> Path:
    """Write a ``pyoctomap.OcTree`` or ``ColorOcTree`` to ``path`` as an ``OcTree`` file: '.ot'
    keeps the log-odds of every node, '.bt' is OctoMap's compact binary (occupied/free only:
    a leaf is occupied when its probability exceeds the tree's occupancy threshold, the one
    the map reports). The live tree is not changed (OctoMap's writeBinary converts to maximum
    likelihood in place, so .bt is written from a copy with the same thresholds)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp(path)
    if path.suffix not in (".ot", ".bt"):
        raise InputError("octree files end in .bt or .ot", path)
    scratch = _tmp(path.with_name(path.stem + "_scratch.ot"))
    try:
        if path.suffix == ".ot":
            if hasattr(tree, "integrateNodeColor"):
                data = tree.write()
                if not data:
                    raise InputError("could not serialise the octree", path)
                tmp.write_bytes(color_ot_to_octree_ot(data))
                ok = True
            else:
                ok = tree.write(str(tmp))
        else:
            copy = _plain_octree(tree, scratch)
            ok = copy.writeBinary(str(tmp))
    finally:
        scratch.unlink(missing_ok=True)
    if not ok:
        tmp.unlink(missing_ok=True)
        raise InputError("could not write the octree", path)
    os.replace(tmp, path)
    return path


def read_octree(path: str | Path):
    """Read a .bt or .ot file -> ``pyoctomap.OcTree``."""
    import pyoctomap

    path = Path(path)
    if not path.is_file():
        raise InputError("octree file not found", path)
    if path.suffix == ".bt":
        tree = pyoctomap.OcTree(0.1)
        if not tree.readBinary(str(path)):
            raise InputError("unreadable OctoMap .bt file", path)
        return tree
    if path.suffix == ".ot":
        head = path.read_bytes()[:400]
        if b"\nid OcTree\n" not in head:
            raise InputError("not an OctoMap OcTree .ot file (id OcTree)", path)
        tree = pyoctomap.OcTree(0.1).read(str(path))
        if tree is None:
            raise InputError("unreadable OctoMap .ot file", path)
        return tree
    raise InputError("octree files end in .bt or .ot", path)


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> Path:
    """Write a coloured point cloud: points (N, 3) metres, colors (N, 3) uint8 RGB."""
    import open3d as o3d

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp(path)
    if len(points) == 0:  # Open3D refuses to write an empty cloud; a valid empty PLY is clearer
        tmp.write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty double x\nproperty double y\n"
                       "property double z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
                       "end_header\n")
        os.replace(tmp, path)
        return path
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, float).reshape(-1, 3)))
    if colors is not None and len(colors):
        pc.colors = o3d.utility.Vector3dVector(np.asarray(colors, float).reshape(-1, 3) / 255.0)
    if not o3d.io.write_point_cloud(str(tmp), pc, write_ascii=False):
        raise InputError("could not write PLY", path)
    os.replace(tmp, path)
    return path


_EMPTY_MESH_PLY = ("ply\nformat ascii 1.0\nelement vertex 0\nproperty double x\nproperty double y\n"
                   "property double z\nelement face 0\nproperty list uchar int vertex_indices\n"
                   "end_header\n")


def write_mesh_ply(path: str | Path, mesh) -> Path:
    """Write an ``open3d.geometry.TriangleMesh`` (vertex colours kept); an empty mesh (a
    short or sparse clip whose TSDF has no surface) is written as a valid empty PLY."""
    import open3d as o3d

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if len(mesh.vertices) == 0:  # Open3D refuses to write an empty mesh
        tmp = _tmp(path)
        tmp.write_text(_EMPTY_MESH_PLY)
        os.replace(tmp, path)
        return path
    if mesh.has_vertex_colors():  # TSDF colour averages can overshoot [0, 1] by rounding
        mesh.vertex_colors = o3d.utility.Vector3dVector(np.clip(np.asarray(mesh.vertex_colors), 0.0, 1.0))
    tmp = _tmp(path)
    if not o3d.io.write_triangle_mesh(str(tmp), mesh):
        raise InputError("could not write mesh PLY", path)
    os.replace(tmp, path)
    return path


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a PLY point cloud -> points (N, 3), colours (N, 3) uint8 or None."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise InputError("PLY file not found", path)
    pc = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pc.points)
    if len(pts) == 0 and b"element vertex 0" not in path.read_bytes()[:400]:
        raise InputError("unreadable PLY file (no points)", path)
    cols = np.clip(np.round(np.asarray(pc.colors) * 255), 0, 255).astype(np.uint8) if pc.has_colors() else None
    return pts, cols
