import numpy as np
from typer.testing import CliRunner

from hybrid_vo.frontend.depth_net import DepthNet
from hybrid_vo.training import save_checkpoint


def test_depth_command_writes_pngs_at_source_resolution(kitti_root, tmp_path):
    from hybrid_vo.cli import app
    from hybrid_vo.io.depth_flow import read_depth_png

    net = DepthNet(enc=(4, 8, 8, 8, 8), dec=(4, 4, 8, 8, 8))
    w = save_checkpoint(tmp_path / "d.pt", net, None, arch=net.arch(), config={"data": {"size": [320, 96]}})
    out = tmp_path / "depth"
    r = CliRunner().invoke(app, ["depth", "--seq", "0", "--root", str(kitti_root), "--frames", "3:5",
                                 "--out", str(out), "--weights", str(w)])
    assert r.exit_code == 0, r.output
    files = sorted(p.name for p in out.glob("*.png"))
    assert files == ["000003.png", "000004.png"]
    d = read_depth_png(out / "000003.png")
    assert d.shape == (376, 1241)
    # untrained net starts near 10 m at the reference focal; KITTI's focal is ~f0
    assert 5.0 < float(np.median(d)) < 20.0


def test_depth_command_missing_weights_is_input_error(kitti_root, tmp_path):
    from hybrid_vo.cli import app
    from hybrid_vo.errors import InputError

    r = CliRunner().invoke(app, ["depth", "--seq", "00", "--root", str(kitti_root), "--out", str(tmp_path),
                                 "--weights", str(tmp_path / "nope.pt")])
    assert isinstance(r.exception, InputError) and "nope.pt" in str(r.exception)


def test_depth_command_adapts_to_the_sequence_first(tmp_path, monkeypatch):
    from hybrid_vo.cli import app
    from hybrid_vo.io.depth_flow import read_depth_png

    monkeypatch.delenv("HYBRID_VO_KITTI", raising=False)   # the synthetic world 07
    runs = {}
    for name, extra in (("plain", []), ("adapted", ["--adapt", "--adapt-steps", "3"])):
        out = tmp_path / name
        r = CliRunner().invoke(app, ["depth", "--seq", "07", "--frames", "40:46", "--out", str(out), *extra])
        assert r.exit_code == 0, r.output
        runs[name] = read_depth_png(out / "000042.png")
    assert (tmp_path / "adapted" / "depth_adapt" / "weights.pt").is_file()
    assert not (tmp_path / "plain" / "depth_adapt").exists()
    ok = (runs["plain"] > 0) & (runs["adapted"] > 0)
    assert ok.mean() > 0.5 and not np.allclose(runs["plain"][ok], runs["adapted"][ok], rtol=1e-3)
