"""hybrid-vo compare: outputs per docs/conventions.md on an analytic street world, real KITTI clips,
short-run reporting, and bad input (exit 2)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_pipeline_scene import StreetSequence  # tests/ is on sys.path (pyproject: pythonpath)

from hybrid_vo.eval.compare import format_table, parse_methods, run_compare
from hybrid_vo.errors import InputError


def _gt_yaml(tmp_path) -> Path:
    p = tmp_path / "cfg.yaml"
    p.write_text("depth:\n  source: gt\nlvo:\n  enabled: false\nskip_strides: []\n")
    return p


def _cli(args) -> int:
    from hybrid_vo.cli import main

    try:
        main(args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def test_compare_writes_design_outputs(tmp_path):
    seq = StreetSequence(16, speed=1.5)
    summ = run_compare("90", sequence=seq, methods=["pnp", "fused", "lvo"], out=tmp_path,
                       config=_gt_yaml(tmp_path), tum=True, plots=True, progress=False)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk == json.loads(json.dumps(summ))
    assert on_disk["sequence"] == "90" and on_disk["frames"] == [0, 15]
    assert on_disk["source"] == "synthetic"
    for m in ("pnp", "fused"):
        r = on_disk["methods"][m]
        assert {"t_rel", "r_rel", "segments", "ate", "fps"} <= set(r)
        P = np.loadtxt(tmp_path / m / "90.txt")
        assert P.shape == (16, 12)
        assert (tmp_path / m / "90.tum").is_file()
    assert np.loadtxt(tmp_path / "gt" / "90.txt").shape == (16, 12)  # the frames run
    assert "skipped" in on_disk["methods"]["lvo"]  # disabled in the config: said, not faked
    # the covariance consistency check ran (on by default) and says what it did per stream
    check = on_disk["fusion_check"]["pnp"]
    assert check["factors"] == 15 and 0 <= check["inflated"] <= 15
    assert check["nees_median_after"] <= check["nees_median_before"] + 1e-9
    # 22 m: no 100 m segment -> drift and per-frame errors instead of NaN
    assert on_disk["short_run"] and on_disk["methods"]["pnp"]["segments"] == 0
    assert on_disk["methods"]["pnp"]["t_rel"] is None
    pf = on_disk["methods"]["pnp"]["per_frame"]
    assert 0 <= pf["scale_err_pct"] < 3.0 and pf["trans_err_m"] < 0.05
    assert on_disk["methods"]["pnp"]["drift"]["drift_t_pct"] < 3.0
    assert on_disk["methods"]["pnp"]["nees"] > 0 and on_disk["methods"]["pnp"]["nees_median"] > 0
    # every pair accepted: the stream's own scale error is its trajectory's
    assert on_disk["methods"]["pnp"]["ok_pairs"] == 15
    assert on_disk["methods"]["pnp"]["ok_scale_err_pct"] == pytest.approx(pf["scale_err_pct"], abs=1e-9)
    text = format_table(on_disk)
    assert "drift %" in text and "pnp" in text and "shorter than" in text
    # plot paths are relative to the output folder, wherever the run started
    assert on_disk["plots"] and all(not Path(p).is_absolute() and (tmp_path / p).is_file()
                                    for p in on_disk["plots"])
    # the footnote explains the columns shown, not the t_rel / r_rel ones left out
    assert "t_rel in %" not in text and "drift: end-point error" in text


class _PnPFailsOnce(StreetSequence):
    """Frame 5's depth is empty: PnP refuses pair 5, the trajectory repeats pair 4's motion."""

    def depth(self, i):
        d = super().depth(i)
        return np.zeros_like(d) if i == 5 else d


def test_compare_scores_a_stream_on_its_own_accepted_pairs(tmp_path):
    seq = _PnPFailsOnce(12, speed=1.5)
    summ = run_compare("90", sequence=seq, methods=["pnp"], out=tmp_path, config=_gt_yaml(tmp_path),
                       plots=False, progress=False)
    r = summ["methods"]["pnp"]
    assert r["ok_pairs"] == 10 and r["status_counts"]["too_few_points"] == 1
    # the accepted pairs alone, from the stream's own measurements: the trajectory's figure
    # also holds the constant-velocity guess of pair 5 (here 0.52 % against 0.42)
    assert r["ok_scale_err_pct"] < 3.0
    assert r["ok_scale_err_pct"] < r["per_frame"]["scale_err_pct"] - 0.05


def test_compare_writes_the_config_it_ran_and_it_repeats(tmp_path):
    """OUT/config.yaml is the full configuration as run: loading it gives the same config, and
    passing it back as --config reproduces the run's poses."""
    from hybrid_vo.config import load_config
    from hybrid_vo.odometry.config import PipelineConfig

    seq = StreetSequence(10, speed=1.5)
    run_compare("90", sequence=seq, methods=["pnp", "fused"], out=tmp_path / "a",
                config=_gt_yaml(tmp_path), plots=False, progress=False)
    ran = load_config(PipelineConfig, tmp_path / "a" / "config.yaml")
    assert ran.depth.source == "gt" and not ran.lvo.enabled and ran.skip_strides == ()
    expected = load_config(PipelineConfig, _gt_yaml(tmp_path))
    expected.run.progress = False  # as run_compare(progress=False) ran it
    assert ran == expected
    run_compare("90", sequence=seq, methods=["pnp", "fused"], out=tmp_path / "b",
                config=tmp_path / "a" / "config.yaml", plots=False, progress=False)
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "a" / "fused" / "90.txt"),
                                  np.loadtxt(tmp_path / "b" / "fused" / "90.txt"))


@pytest.mark.parametrize("yaml_text,key", [
    ("fusion:\n  robust: hubr\n", "fusion.robust"),
    ("fusion:\n  mode: isam\n", "fusion.mode"),
    ("depth:\n  source: lerned\n", "depth.source"),
    ("fusion:\n  pnp_cov_scale: [1, 2, 3]\n", "fusion.pnp_cov_scale"),
    ("fusion:\n  lvo_align_window: 0\n", "fusion.lvo_align_window"),
    ("depth:\n  weights: /no/such/depth.pt\n", "depth.weights"),
    ("skip_strides: [1]\n", "skip_strides"),
    ("run:\n  checkpoint_every: 2.5\n", "run.checkpoint_every"),
])
def test_bad_config_values_are_refused_before_any_work(tmp_path, capsys, yaml_text, key):
    """Exit 2 with one line naming the key, before the sequence is even opened."""
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml_text)
    rc = _cli(["compare", "--seq", "05", "--root", str(tmp_path / "no_such_root"), "--config", str(cfg),
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and f"config.{key}" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_long_run_has_kitti_segments(tmp_path):
    seq = StreetSequence(56, speed=2.0)  # 110 m
    summ = run_compare("91", sequence=seq, methods=["pnp"], out=tmp_path,
                       config=_gt_yaml(tmp_path), plots=False, progress=False)
    r = summ["methods"]["pnp"]
    assert not summ["short_run"] and r["segments"] > 0 and r["t_rel"] is not None
    assert r["t_rel"] < 3.0
    assert "t_rel %" in format_table(summ)


def test_methods_are_validated():
    assert parse_methods("pnp, fused,pnp") == ["pnp", "fused"]
    with pytest.raises(InputError, match="unknown method"):
        parse_methods("pnp,orb")


def test_cli_bad_input_exits_2(tmp_path, capsys):
    assert _cli(["compare", "--seq", "05", "--methods", "orb", "--out", str(tmp_path)]) == 2
    assert "unknown method" in capsys.readouterr().err
    assert _cli(["compare", "--seq", "xx", "--out", str(tmp_path)]) == 2
    assert _cli(["compare", "--seq", "05", "--size", "big", "--out", str(tmp_path)]) == 2


def test_cli_on_real_kitti_clip(kitti_root, tmp_path, capsys):
    """Clip 01 grey, frames 0-20 with SGBM depth (stereo), plus bad real input. PnP measured
    7.5 % mean per-pair scale error and 0.120 deg rotation error per pair (this command); the
    bounds leave a margin over those."""
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("depth:\n  source: sgbm\nlvo:\n  enabled: false\n")
    rc = _cli(["compare", "--seq", "01", "--root", str(kitti_root), "--camera", "0", "--frames", "0:21",
               "--methods", "pnp,fused", "--out", str(tmp_path / "o"), "--config", str(cfg), "--no-plots"])
    io = capsys.readouterr()
    assert rc == 0, io.err
    summ = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summ["source"] == "kitti" and summ["frames"] == [0, 20]
    r = summ["methods"]["pnp"]
    assert r["segments"] == 0 and r["per_frame"]["scale_err_pct"] < 12.0
    assert r["per_frame"]["rot_err_deg"] < 0.2
    assert "shorter than" in io.err
    # a clip of one frame
    rc = _cli(["compare", "--seq", "01", "--root", str(kitti_root), "--camera", "0", "--frames", "3:4",
               "--out", str(tmp_path / "one"), "--config", str(cfg)])
    assert rc == 2 and "at least 2" in capsys.readouterr().err


class _NoGroundTruth(StreetSequence):
    @property
    def poses(self):  # like KITTI test sequences 11-21 or a raw drive
        return None


def test_compare_without_ground_truth_writes_poses_and_a_plot(tmp_path):
    summ = run_compare("91", sequence=_NoGroundTruth(8, name="91"), methods=["pnp", "fused"], out=tmp_path,
                       config=_gt_yaml(tmp_path), plots=True, progress=False)
    assert "no ground truth: errors not computed" in summ["notes"]
    assert not summ["short_run"] and summ["path_length_m"] is None
    for m in ("pnp", "fused"):
        assert summ["methods"][m]["t_rel"] is None and summ["methods"][m]["fps"] > 0
        assert np.loadtxt(tmp_path / m / "91.txt").shape == (8, 12)
    assert summ["plots"] == ["trajectories_91.png"]
    assert not (tmp_path / "gt").exists()
    assert "pnp" in format_table(summ)


def test_streams_without_fused_build_no_graph(tmp_path):
    summ = run_compare("92", sequence=StreetSequence(8, name="92"), methods=["pnp"], out=tmp_path,
                       config=_gt_yaml(tmp_path), plots=False, progress=False)
    assert set(summ["methods"]) == {"pnp"} and not (tmp_path / "fused").exists()
    assert not any("fused" in n for n in summ["notes"])


# --- the fixed-height baseline's camera: the road stream's, or the paper's VISO2-M values ----

ROAD_CAMERAS = [  # (data source, road overrides, sequence's rig pitch, the camera the road stream resolves)
    ("synthetic", {}, None, (1.65, 0.0)),
    ("kitti", {}, None, (1.65, -0.012)),
    ("synthetic", {}, -0.017, (1.65, -0.017)),  # a world along a real trajectory knows its rig
    ("synthetic", {"road.camera_height_m": 1.5, "road.pitch_rad": -0.02}, -0.017, (1.5, -0.02)),
]


@pytest.mark.parametrize("source, over, rig, expect", ROAD_CAMERAS)
def test_baseline_camera_is_the_road_streams(source, over, rig, expect):
    """By default the baseline's camera is what the pipeline's road stream is built with
    (make_road_stream, as OdometryStep builds it): the configured pitch, else the sequence's
    rig pitch, else the source's; "paper" gives VISO2-M's 1.7 m, -0.03 rad."""
    from hybrid_vo.config import load_config
    from hybrid_vo.eval.compare import baseline_camera
    from hybrid_vo.odometry.config import PipelineConfig
    from hybrid_vo.road.stream import make_road_stream

    cfg = load_config(PipelineConfig, None, over)
    road = make_road_stream(StreetSequence(2).intrinsics, source, cfg.road, rig).cfg
    cam = baseline_camera(cfg, source, rig_pitch_rad=rig)
    assert (cam["height_m"], cam["pitch_rad"]) == (road.camera_height_m, road.pitch_rad) == expect
    assert cam["from"] == "road"
    paper = baseline_camera(cfg, source, "paper")
    assert (paper["height_m"], paper["pitch_rad"], paper["from"]) == (1.7, -0.03, "paper")


def _record_baseline(monkeypatch) -> list:
    """Replace the fixed-height baseline by a recorder of the camera it is called with (it
    still runs the real one) and return the record."""
    import baselines.mono_fixed_height as mono

    calls, real = [], mono.run_mono_fixed_height

    def spy(seq, height=mono.PAPER_CAMERA[0], pitch=mono.PAPER_CAMERA[1], **kw):
        calls.append((height, pitch))
        return real(seq, height=height, pitch=pitch, **kw)

    monkeypatch.setattr(mono, "run_mono_fixed_height", spy)
    return calls


def test_compare_runs_the_baseline_with_the_road_streams_camera(tmp_path, monkeypatch):
    """In one run the baseline and the road stream see the same camera: a KITTI source with
    the road's height set in the config (1.60 m) and KITTI's pitch (-0.012), named in the
    summary and the table's notes."""
    from hybrid_vo.odometry import step

    calls, built, make = _record_baseline(monkeypatch), [], step.make_road_stream

    def make_spy(*args, **kw):  # the road stream as the pipeline builds it
        rs = make(*args, **kw)
        built.append((rs.cfg.camera_height_m, rs.cfg.pitch_rad))
        return rs

    monkeypatch.setattr(step, "make_road_stream", make_spy)
    summ = run_compare("93", sequence=StreetSequence(8, name="93", source="kitti"),
                       methods=["baseline", "pnp", "road"], out=tmp_path, config=_gt_yaml(tmp_path),
                       overrides={"road.camera_height_m": 1.6}, plots=False, progress=False)
    assert calls == built == [(1.6, -0.012)]
    assert summ["methods"]["baseline"]["camera"] == {"height_m": 1.6, "pitch_rad": -0.012, "from": "road"}
    assert np.loadtxt(tmp_path / "baseline" / "93.txt").shape == (8, 12)
    note = "baseline: the road stream's camera, height 1.60 m, pitch -0.012 rad"
    assert note in summ["notes"] and f"note: {note}" in format_table(summ)


def test_compare_baseline_camera_paper_restores_viso2m_values(tmp_path, monkeypatch, capsys):
    """--baseline-camera paper: the baseline runs at the paper's 1.7 m, -0.03 rad on a synthetic
    world (whose road stream would take 1.65 m, level), and says so."""
    calls = _record_baseline(monkeypatch)
    summ = run_compare("94", sequence=StreetSequence(6, name="94"), methods=["baseline"], out=tmp_path / "a",
                       plots=False, progress=False, baseline_cam="paper")
    assert calls == [(1.7, -0.03)]
    assert summ["methods"]["baseline"]["camera"] == {"height_m": 1.7, "pitch_rad": -0.03, "from": "paper"}
    assert "baseline: the paper's VISO2-M camera, height 1.70 m, pitch -0.030 rad" in summ["notes"]
    run_compare("94", sequence=StreetSequence(6, name="94"), methods=["baseline"], out=tmp_path / "b",
                plots=False, progress=False)
    assert calls[1] == (1.65, 0.0)  # the default: the synthetic world's own camera


def test_cli_refuses_an_unknown_baseline_camera(tmp_path, capsys):
    rc = _cli(["compare", "--seq", "05", "--root", str(tmp_path / "no_such_root"), "--baseline-camera", "viso",
               "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "--baseline-camera" in err and "'viso'" in err and "road, paper" in err, err
    assert not (tmp_path / "o").exists()
