"""Pair cache: contents, labels, resume (no recompute), rebuild on other settings, errors."""
import numpy as np
import pytest

from hybrid_vo.datasets.base import Sequence
from hybrid_vo.errors import InputError
from hybrid_vo.geometry.camera import Intrinsics
from hybrid_vo.geometry.se3 import pose_from_xyz_euler
from hybrid_vo.lvo.data import (PairDataset, build_pair_cache, inverse_depth, load_pair_cache,
                                split_train_val)


class TinySeq(Sequence):
    def __init__(self, n=5, with_poses=True):
        self.name, self.camera, self.source = "77", 2, "synthetic"
        self.frame_ids = np.arange(n)
        self.intrinsics = Intrinsics(50.0, 50.0, 15.5, 7.5, 32, 16)
        t = np.stack([np.zeros(n), np.zeros(n), np.arange(n) * 0.8], 1)
        self._poses = pose_from_xyz_euler(t, np.zeros((n, 3))) if with_poses else None
        self.calls = 0

    def image(self, i):
        return np.full((16, 32, 3), i, np.uint8)

    @property
    def poses(self):
        return self._poses

    def depth(self, i):
        self.calls += 1
        d = np.full((16, 32), 10.0 - i, np.float32)
        d[0, :] = 0.0  # sky
        return d

    def flow(self, i):
        return np.full((16, 32, 2), 0.5 * i, np.float32)


def test_cache_contents_and_resume(tmp_path):
    s = TinySeq()
    p = build_pair_cache(s, tmp_path / "c.npz", flow="gt", depth="gt", progress=False)
    ps = load_pair_cache(p)
    assert len(ps) == 4 and ps.inv_depth.shape == (5, 16, 32) and ps.flow.shape == (4, 16, 32, 2)
    np.testing.assert_allclose(ps.t[:, 2], 0.8)
    np.testing.assert_allclose(ps.inv_depth[2, 5, 5], 1 / 8.0, rtol=1e-6)
    assert np.all(ps.inv_depth[:, 0] == 0)
    calls = s.calls
    build_pair_cache(s, p, flow="gt", depth="gt", progress=False)
    assert s.calls == calls  # reused, nothing recomputed
    build_pair_cache(s, p, flow="gt", depth="gt", extra_meta={"seed": 3}, progress=False)
    assert s.calls == 2 * calls  # other settings: rebuilt
    assert not list(tmp_path.glob(".*tmp*"))
    ds = PairDataset([ps])
    item = ds[3]
    assert item["flow"].shape == (2, 16, 32) and item["invd_k1"].shape == (1, 16, 32)
    assert float(item["cx"]) == pytest.approx(15.5)
    tr, va = split_train_val(ps, 0.5)
    assert len(tr) + len(va) == 4


def test_cache_errors(tmp_path):
    with pytest.raises(InputError, match="poses"):
        build_pair_cache(TinySeq(with_poses=False), tmp_path / "x.npz", flow="gt", progress=False)
    with pytest.raises(InputError):
        build_pair_cache(TinySeq(), tmp_path / "y.npz", flow="raft", progress=False)
    (tmp_path / "bad.npz").write_bytes(b"junk")
    with pytest.raises(InputError):
        load_pair_cache(tmp_path / "bad.npz")


def test_inverse_depth():
    d = np.array([[2.0, 0.0], [np.nan, -1.0]])
    np.testing.assert_allclose(inverse_depth(d), [[0.5, 0.0], [0.0, 0.0]])


def test_exact_flow_overflow_is_clipped(tmp_path):
    class Huge(TinySeq):
        def flow(self, i):
            f = super().flow(i)
            f[0, 0] = [1e6, np.nan]
            return f

    ps = load_pair_cache(build_pair_cache(Huge(), tmp_path / "h.npz", flow="gt", progress=False))
    assert np.all(np.isfinite(ps.flow.astype(np.float32)))
    assert ps.flow[0, 0, 0, 0] == pytest.approx(4 * 32) and ps.flow[0, 0, 0, 1] == 0


def test_pair_depth_is_the_package_depth_source(tmp_path):
    """The cache reads depth through hybrid_vo.frontend.depth_source.DepthSource (one policy)."""
    from hybrid_vo.frontend.depth_source import DepthSource
    from hybrid_vo.lvo.data import pair_depth_source

    s = TinySeq()
    src = pair_depth_source(s, "gt")
    assert isinstance(src, DepthSource) and src.kind == "gt"
    np.testing.assert_array_equal(src(3), s.depth(3))
    with pytest.raises(InputError, match="gt, sgbm or predicted"):
        build_pair_cache(s, tmp_path / "z.npz", flow="gt", depth="bogus", progress=False)
    with pytest.raises(InputError, match="sgbm"):   # TinySeq has no right camera
        build_pair_cache(s, tmp_path / "z.npz", flow="gt", depth="sgbm", progress=False)


def test_stride_pairs(tmp_path):
    """Stride 2: pairs (0, 2), (2, 4), (4, 6) with their labels and those frames' depth."""
    s = TinySeq(n=7)
    ps = load_pair_cache(build_pair_cache(s, tmp_path / "k2.npz", flow="dis", depth="gt", stride=2,
                                          progress=False))
    assert len(ps) == 3 and ps.inv_depth.shape == (4, 16, 32) and ps.meta["stride"] == 2
    np.testing.assert_allclose(ps.t[:, 2], 1.6)
    np.testing.assert_allclose(ps.inv_depth[:, 5, 5], [1 / 10.0, 1 / 8.0, 1 / 6.0, 1 / 4.0], rtol=1e-6)
    with pytest.raises(InputError, match="consecutive"):
        build_pair_cache(s, tmp_path / "g.npz", flow="gt", depth="gt", stride=2, progress=False)
    with pytest.raises(InputError, match="stride"):
        build_pair_cache(s, tmp_path / "z.npz", flow="dis", depth="gt", stride=7, progress=False)


def test_associated_inputs_on_disk_and_road_rescaled(tmp_path, monkeypatch):
    """The association is written once beside the cache (memory-mapped, reused, the same as
    in memory); the road input divides both inverse depths of pair k by frame k's factor."""
    import hybrid_vo.lvo.assoc_cache as D

    ps = load_pair_cache(build_pair_cache(TinySeq(), tmp_path / "c.npz", flow="gt", depth="gt", progress=False))
    x = D.associated_inputs(ps)
    assert isinstance(x, np.memmap) and x.shape == (4, 4, 16, 32) and x.dtype == np.float16
    path = D.associated_path(ps)
    assert path.is_file() and path.parent == tmp_path and not list(tmp_path.glob(".*tmp*"))
    np.testing.assert_array_equal(np.asarray(x), D.associated_inputs(ps, to_disk=False))
    np.testing.assert_allclose(x[2, 3, 5, 5], 1 / 8.0, rtol=1e-3)           # D_k
    np.testing.assert_allclose(x[2, 2, 5, 5], 1 / 7.0 - 1 / 8.0, rtol=2e-2)  # F_Z, flow ~1 px
    mtime = path.stat().st_mtime_ns
    D.associated_inputs(ps)
    assert path.stat().st_mtime_ns == mtime  # reused
    monkeypatch.setattr(D, "pair_depth_factors", lambda p: np.array([2.0, 4.0, 2.0, 1.0, 1.0]))
    xr = D.associated_inputs(ps, "road")
    assert D.associated_path(ps, "road") != path
    np.testing.assert_allclose(xr[1, 3, 5, 5], (1 / 9.0) / 4.0, rtol=1e-3)
    np.testing.assert_allclose(xr[1, 2, 5, 5], (1 / 8.0 - 1 / 9.0) / 4.0, rtol=3e-2)
    with pytest.raises(InputError, match="depth input"):
        D.associated_inputs(ps, "metric")


def test_road_depth_factors_undo_a_long_depth():
    """A flat road whose depth reads 30 % long: the factor converges to 1 / 1.3."""
    from hybrid_vo.road.stream import road_depth_factors
    from hybrid_vo.synth.rig import kitti_intrinsics

    intr = kitti_intrinsics((320, 96))
    v = np.arange(96, dtype=np.float64)[:, None] * np.ones((1, 320))
    with np.errstate(divide="ignore"):
        z = np.where(v > intr.cy + 2, 1.65 * intr.fy / (v - intr.cy), 0.0)
    depth = (1.3 * z).astype(np.float32)
    f = road_depth_factors([depth] * 8, intr, "synthetic")
    assert f.shape == (8,)
    np.testing.assert_allclose(f[-1], 1 / 1.3, rtol=0.02)


def test_pair_cache_large_arrays_are_memory_maps_equal_to_the_npz(tmp_path):
    """flow and inverse depth come back as read-only memory maps of the uncompressed cache
    (nothing read until used), equal to numpy's own read; a compressed npz is read whole."""
    from hybrid_vo.lvo.data import npz_member_memmap

    p = build_pair_cache(TinySeq(), tmp_path / "m.npz", flow="gt", depth="gt", progress=False)
    ps = load_pair_cache(p)
    with np.load(p) as z:
        assert isinstance(ps.flow, np.memmap) and isinstance(ps.inv_depth, np.memmap)
        np.testing.assert_array_equal(ps.flow, z["flow"])
        np.testing.assert_array_equal(ps.inv_depth, z["inv_depth"])
        arrays = {k: z[k] for k in z.files}
    with pytest.raises(ValueError):
        ps.flow[0, 0, 0, 0] = 1.0
    c = tmp_path / "c.npz"
    np.savez_compressed(c, **arrays)
    assert npz_member_memmap(c, "flow") is None
    pc = load_pair_cache(c)
    assert not isinstance(pc.flow, np.memmap)
    np.testing.assert_array_equal(pc.flow, ps.flow)
