"""PLY writers of hybrid_vo.mapping.io: empty geometry gives a valid empty file."""
import numpy as np
import pytest

o3d = pytest.importorskip("open3d")

from hybrid_vo.mapping.io import read_ply, write_mesh_ply, write_ply  # noqa: E402


def test_empty_mesh_is_a_valid_empty_ply(tmp_path):
    """A TSDF with no surface (short sparse clip) yields an empty mesh: it is written, and
    Open3D reads it back as a mesh of 0 vertices and 0 triangles."""
    p = write_mesh_ply(tmp_path / "sub" / "mesh.ply", o3d.geometry.TriangleMesh())
    assert p.is_file() and not list(p.parent.glob(".*tmp*"))
    m = o3d.io.read_triangle_mesh(str(p))
    assert len(m.vertices) == 0 and len(m.triangles) == 0
    assert p.read_text().startswith("ply\n")


def test_mesh_round_trip_keeps_triangles_and_clips_colours(tmp_path):
    m = o3d.geometry.TriangleMesh.create_box(1.0, 2.0, 3.0)
    m.vertex_colors = o3d.utility.Vector3dVector(np.full((len(m.vertices), 3), 1.2))
    p = write_mesh_ply(tmp_path / "box.ply", m)
    r = o3d.io.read_triangle_mesh(str(p))
    assert len(r.vertices) == 8 and len(r.triangles) == 12
    np.testing.assert_allclose(np.asarray(r.vertex_colors), 1.0)


def test_empty_point_cloud_round_trip(tmp_path):
    p = write_ply(tmp_path / "empty.ply", np.zeros((0, 3)))
    pts, cols = read_ply(p)
    assert pts.shape == (0, 3) or len(pts) == 0


def test_write_map_ends_on_a_clip_without_surface(tmp_path):
    """A short sparse clip leaves the TSDF without a surface (here: two frames whose few
    valid depth pixels see different places, none seen by two views): write_map still
    writes every file, mesh.ply empty (it raised "could not write mesh PLY" before)."""
    from hybrid_vo.datasets.factory import open_sequence
    from hybrid_vo.mapping.build import fuse_sequence, map_config, write_map
    from map_scene import INTR
    from test_map_cli import make_scene_kitti

    seq = open_sequence("03", root=make_scene_kitti(tmp_path / "kitti"), frames=(0, 2), size=(INTR.width, INTR.height))
    poses = np.asarray(seq.poses)
    assert len(seq) == 2
    def sparse_depth(i):
        d = np.zeros((INTR.height, INTR.width), np.float32)
        (d[14:34, 6:30] if i else d[14:34, 66:90])[...] = 5.0   # a wall patch, left or right
        return d

    builder = fuse_sequence(seq, poses, sparse_depth, map_config(resolution=0.25, voxel=0.2), progress=False)
    assert builder.cfg.tsdf.min_weight >= 2
    out = tmp_path / "map"
    out.mkdir()
    stats = write_map(builder, out, seq, poses, seq_id="03", depth="gt", poses="gt")
    assert stats["tsdf_points"] == 0
    assert len(o3d.io.read_triangle_mesh(str(out / "mesh.ply")).vertices) == 0
    assert (out / "map_stats.json").is_file() and (out / "preview.png").is_file()
