"""``hybrid-vo calibrate``: PnP covariance multipliers on a short synthetic world (exit 0,
calibration.json, YAML for --config), bad input exit 2, the test split refused unless allowed."""
from __future__ import annotations

import json

import pytest

from cli_helpers import run


def test_calibrate_short_world_with_gt_depth(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    cfg = tmp_path / "gt.yaml"
    cfg.write_text("depth:\n  source: gt\nrun:\n  progress: false\n")
    # 05 is a test-split world: calibrating on it needs --allow-test-split
    code, out, err = run(["calibrate", "--seqs", "5", "--frames", "16", "--config", str(cfg),
                          "--out", str(tmp_path / "cal"), "--json", "--allow-test-split"], capsys)
    assert code == 0, err
    res = json.loads(out)
    assert res == json.loads((tmp_path / "cal" / "calibration.json").read_text())
    assert res["depth_source"] == "gt" and res["statistic"] == "mean" and res["sequences"] == ["05"]
    assert res["pairs_per_stride"]["1"] > 5
    # the multiplier is the pooled mean block NEES over 3 (gt depth: no robust median)
    assert res["pnp.essential_cov_scale_rot"] == pytest.approx(res["mean_nees_unscaled"]["1"]["rot"] / 3)
    assert res["pnp.essential_cov_scale_trans"] == pytest.approx(res["mean_nees_unscaled"]["1"]["trans"] / 3)
    assert "skip_cov_scale" in res and "05 stride 1:" in err
    code, out, _ = run(["calibrate", "--seqs", "5", "--frames", "16", "--config", str(cfg),
                        "--out", str(tmp_path / "cal"), "--allow-test-split"], capsys)
    import yaml

    y = yaml.safe_load(out)
    assert code == 0 and y["pnp"]["essential_cov_scale_rot"] == pytest.approx(res["pnp.essential_cov_scale_rot"], rel=1e-2)


@pytest.mark.parametrize("args, needle", [(["--seqs", "x1"], "--seq"), (["--frames", "2"], "--frames"),
                                          (["--config", "/nonexistent/c.yaml"], "c.yaml")])
def test_calibrate_bad_input_exit_2(tmp_path, capsys, args, needle):
    code, _, err = run(["calibrate", "--out", str(tmp_path / "o"), *args], capsys)
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("seqs, named", [("5", "05"), ("00,10,3", "03, 10")])
def test_calibrate_refuses_the_test_split(tmp_path, capsys, seqs, named):
    """The paper's test worlds report the results: calibrating on them is refused (exit 2, one
    line naming them) before any world is made."""
    code, out, err = run(["calibrate", "--seqs", seqs, "--frames", "16", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and out == "", err
    assert f"{named} belong to the test split" in err and "--allow-test-split" in err
    assert len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()
