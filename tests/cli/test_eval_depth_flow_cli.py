"""``hybrid-vo eval depth`` and ``hybrid-vo eval flow`` on a short synthetic world (and the
real KITTI clips when present): exit 0, report files; bad input exit 2 with one line."""
from __future__ import annotations

import json

import pytest

from cli_helpers import run


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("synth_cache")


def test_eval_depth_synthetic(tmp_path, capsys, cache, monkeypatch):
    monkeypatch.delenv("HYBRID_VO_KITTI", raising=False)
    monkeypatch.chdir(tmp_path)  # no data/kitti here
    code, out, err = run(["eval", "depth", "--synth", "05:2000:3", "--synth-cache", str(cache),
                          "--out", str(tmp_path / "o")], capsys)
    assert code == 0, err
    rep = json.loads((tmp_path / "o" / "eval_depth.json").read_text())
    learned, sgbm = rep["results"]["synthetic_test/learned"], rep["results"]["synthetic_test/sgbm"]
    # the shipped weights measured 0.107 / 0.897 here (the previous weights 0.202 / 0.580); the
    # bounds leave 30 % over the first and fail the second
    assert learned["metric"]["images"] == 3 and 0 < learned["metric"]["abs_rel"] < 0.14
    assert learned["metric"]["a1"] > 0.80
    # the confidence channel ranks the error (measured rho 0.51) and its confident pixels are
    # better than the rest (0.042 against 0.145 at >= 0.5)
    conf = learned["confidence"]
    assert conf["spearman"] > 0.3 and conf["kept"]["0.5"]["abs_rel_kept"] < 0.5 * conf["mean_true_rel"]
    assert 0 < sgbm["coverage_of_gt"] <= 1
    assert "synthetic_test/learned" in out and "no KITTI root" in err
    assert (tmp_path / "o" / "eval_depth.png").read_bytes()[:4] == b"\x89PNG"


def test_eval_depth_kitti_velodyne(tmp_path, capsys, kitti_root):
    code, out, err = run(["eval", "depth", "--root", str(kitti_root), "--seq", "0", "--frames", "0:2",
                          "--synth", "", "--no-sgbm", "--out", str(tmp_path), "--json"], capsys)
    assert code == 0, err
    rep = json.loads(out)
    assert list(rep["results"]) == ["kitti_00_velodyne/learned"]
    assert rep["results"]["kitti_00_velodyne/learned"]["metric"]["images"] == 2


def test_eval_flow_synthetic(tmp_path, capsys, cache):
    code, out, err = run(["eval", "flow", "--synth", "05:2000:3", "--synth-cache", str(cache), "--real", "",
                          "--backends", "dis_fast,learned", "--strides", "2", "--out", str(tmp_path), "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)["results"]
    assert set(res) == {"dis_fast", "learned"} and res["dis_fast"]["synthetic"]["pairs"] == 2
    assert res["dis_fast"]["synthetic_stride_2"]["pairs"] == 1   # frames 0 -> 2
    assert json.loads((tmp_path / "eval_flow.json").read_text())["results"] == res
    bands = res["dis_fast"]["synthetic"]["epe_by_displacement"]
    assert list(bands) == ["0-2 px", "2-8 px", "8-32 px", ">=32 px"]
    assert sum(res["dis_fast"]["synthetic"]["pixels_by_displacement"]) > 2 * 320 * 96 * 0.9


@pytest.mark.parametrize("args, needle", [
    (["depth", "--synth", "05:x"], "--synth"),
    (["depth", "--root", "/nonexistent/kitti"], "/nonexistent/kitti"),
    (["depth", "--weights", "/nonexistent/w.pt"], "/nonexistent/w.pt"),
    (["depth", "--seq", "abc"], "--seq"),
    (["flow", "--backends", "farneback"], "--backends"),
    (["flow", "--real", "00"], "--real"),
    (["flow", "--synth", "", "--real", ""], "nothing to evaluate"),
    (["flow", "--fb-thresh", "0"], "--fb-thresh"),
    (["flow", "--strides", "1"], "--strides"),
    (["flow", "--strides", "two"], "--strides"),
    (["flow", "--moving-cars", "-1"], "--moving-cars"),
    (["real", "--data", "/nonexistent/data"], "/nonexistent/data"),
    (["real", "--data", ".", "--methods", "viso"], "--methods"),
    (["real", "--data", ".", "--reference", "lidar"], "--reference"),
])
def test_eval_depth_flow_bad_input_exit_2(tmp_path, capsys, monkeypatch, args, needle):
    monkeypatch.delenv("HYBRID_VO_KITTI", raising=False)
    monkeypatch.chdir(tmp_path)
    code, _, err = run(["eval", *args, "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and needle in err, err
    assert len(err.strip().splitlines()) == 1, err


def test_eval_without_gt_est_or_subcommand_exit_2(capsys):
    code, _, err = run(["eval", "--gt", "a.txt"], capsys)
    assert code == 2 and "--gt and --est" in err and len(err.strip().splitlines()) == 1
