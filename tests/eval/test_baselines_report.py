"""``hybrid-vo eval baselines`` (hybrid_vo.eval.baselines_report): both baselines on a synthetic
world (a table row per method, finite t_rel, runs reused) and on the real KITTI clips when
present; bad options exit 2 naming the option."""
from __future__ import annotations

import json
import math

import pytest

from cli_helpers import run


@pytest.fixture()
def no_kitti(tmp_path, monkeypatch):
    monkeypatch.delenv("HYBRID_VO_KITTI", raising=False)
    monkeypatch.chdir(tmp_path)   # no data/kitti here


def _cache():
    from hybrid_vo.synth.export import default_cache_dir

    return str(default_cache_dir())


def test_a_synthetic_world_gives_a_row_per_method_with_finite_t_rel(tmp_path, capsys, no_kitti):
    out = tmp_path / "o"
    argv = ["eval", "baselines", "--out", str(out), "--synth", "07", "--synth-frames", "140",
            "--synth-cache", _cache()]
    code, stdout, err = run(argv, capsys)
    assert code == 0, err
    assert "skipping the real-data part" in err
    names = ["synth07_320x96_n140_mono", "synth07_320x96_n140_mono_h1.65_p0.0", "synth07_320x96_n140_stereo"]
    rep = json.loads((out / "report.json").read_text())
    assert [r["name"] for r in rep["runs"]] == names and rep["velodyne_icp"] == {}
    for r in rep["runs"]:
        # 140 frames of world 07 run 100 m or more: the KITTI metric has segments
        assert r["segments"] > 0 and math.isfinite(r["t_rel"]) and math.isfinite(r["scale_ratio_median"])
    by = {r["name"]: r for r in rep["runs"]}
    # stereo has the metric scale (measured at 150 frames: ratio 0.99, t_rel 1.1 %); mono with
    # the world's own camera (1.65 m, level) beats mono with the paper's (1.9 against 8.9 %)
    assert abs(by[names[2]]["scale_ratio_median"] - 1) < 0.05 and by[names[2]]["t_rel"] < 3
    assert by[names[1]]["t_rel"] < by[names[0]]["t_rel"]
    md = (out / "report.md").read_text()
    assert sum(line.startswith(f"| {n} |") for n in names for line in md.splitlines()) == 3
    assert md in stdout and (out / "runs" / f"{names[2]}.txt").is_file()
    assert not (out / "scale_per_frame.png").exists()   # no KITTI runs
    # a second report reuses the runs (the timings are those of the first)
    code, stdout2, err = run(argv, capsys)
    assert code == 0, err
    assert json.loads((out / "report.json").read_text()) == rep and stdout2 == stdout


@pytest.mark.slow   # five clips, both methods and the velodyne ICP: about 35 s
def test_the_real_clips(tmp_path, capsys, kitti_root):
    code, _, err = run(["eval", "baselines", "--out", str(tmp_path), "--kitti", str(kitti_root),
                        "--sizes", "320x96", "--synth", ""], capsys)
    assert code == 0, err
    rep = json.loads((tmp_path / "report.json").read_text())
    assert len(rep["runs"]) == 10 and {r["method"] for r in rep["runs"]} == {"mono", "stereo"}
    assert all(math.isfinite(r["trans_err_median_m"]) for r in rep["runs"])
    if "00" in rep["velodyne_icp"]:
        assert any("scale_ratio_vs_icp_median" in r for r in rep["runs"])
    assert (tmp_path / "scale_per_frame.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("argv, option", [
    (["--sizes", "320by96"], "--sizes"),
    (["--synth-sizes", "full"], "--synth-sizes"),
    (["--synth", "seven"], "--synth"),
    (["--synth-frames", "1"], "--synth-frames"),
    (["--kitti", "no/such/root"], "--kitti"),
])
def test_bad_options_exit_2_naming_them(argv, option, tmp_path, capsys, no_kitti):
    code, _, err = run(["eval", "baselines", "--out", str(tmp_path / "o"), *argv], capsys)
    assert code == 2 and option in err and err.count("\n") == 1
