import numpy as np
import pytest

from hybrid_vo.io.depth_flow import read_depth_png, read_flow, write_depth_png, write_flow
from hybrid_vo.errors import InputError


def test_depth_png_roundtrip_and_invalid(tmp_path):
    d = np.array([[1.0, 0.0, np.nan], [80.0, -3.0, 300.0]])
    p = tmp_path / "d.png"
    write_depth_png(p, d)
    r = read_depth_png(p)
    assert r.dtype == np.float32
    np.testing.assert_allclose(r[0, 0], 1.0)
    np.testing.assert_allclose(r[1, 0], 80.0)
    assert r[0, 1] == 0 and r[0, 2] == 0 and r[1, 1] == 0
    assert r[1, 2] == pytest.approx(65535 / 256)
    assert not list(tmp_path.glob(".*tmp*"))


def test_flow_roundtrip_and_errors(tmp_path):
    f = np.random.default_rng(0).normal(size=(4, 5, 2)).astype(np.float32)
    write_flow(tmp_path / "f.npy", f)
    np.testing.assert_array_equal(read_flow(tmp_path / "f.npy"), f)
    np.save(tmp_path / "bad.npy", np.zeros((4, 5)))
    with pytest.raises(InputError, match="bad.npy"):
        read_flow(tmp_path / "bad.npy")
    with pytest.raises(InputError, match="not found"):
        read_depth_png(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="junk.png"):
        read_depth_png(tmp_path / "junk.png")
