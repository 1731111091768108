"""The shipped pipeline presets: each loads as a checked config, says what it changes (fast
drops L-VO and the skip factors, accurate adds a stride), a --config goes on top of it, an
unknown name is refused (exit 2), and a fast run writes its preset and skips L-VO with the
reason."""
from __future__ import annotations

import json

import pytest
from test_pipeline_scene import StreetSequence  # tests/ is on sys.path (pyproject: pythonpath)

from hybrid_vo.errors import InputError
from hybrid_vo.odometry.config import PipelineConfig, load_pipeline_config
from hybrid_vo.presets import PRESETS, preset_path


def test_default_preset_is_the_defaults():
    assert load_pipeline_config("default") == PipelineConfig()


def test_fast_and_accurate_change_what_they_say():
    fast, acc, ref = load_pipeline_config("fast"), load_pipeline_config("accurate"), PipelineConfig()
    assert not fast.lvo.enabled and fast.skip_strides == () and not fast.pnp.klt_warp
    assert fast.fusion.streams == ("pnp", "road") and fast.road.enabled
    assert acc.skip_strides == (2, 3) and acc.flow.preset == "medium" and acc.lvo.enabled
    assert fast.depth == ref.depth and acc.fusion == ref.fusion   # what a preset leaves alone stays


def test_config_goes_on_top_of_the_preset(tmp_path):
    over = tmp_path / "mine.yaml"
    over.write_text("skip_strides: [2]\nfusion:\n  mode: isam2\n")
    cfg = load_pipeline_config("fast", over, overrides={"pnp.ransac_px": 1.5})
    assert cfg.skip_strides == (2,) and cfg.fusion.mode == "isam2" and cfg.pnp.ransac_px == 1.5
    assert not cfg.lvo.enabled                                     # the preset's, untouched


def test_unknown_preset_is_refused(tmp_path, capsys):
    from hybrid_vo.cli import main

    with pytest.raises(InputError, match="fast, default, accurate"):
        preset_path("turbo")
    with pytest.raises(SystemExit) as exc:
        main(["compare", "--seq", "05", "--preset", "turbo", "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "--preset must be one of" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert all(preset_path(p).is_file() for p in PRESETS)


def test_fast_run_records_its_preset_and_skips_lvo(tmp_path):
    from hybrid_vo.eval.compare import run_compare

    summ = run_compare("90", sequence=StreetSequence(8, speed=1.5), methods=["pnp", "lvo", "fused"],
                       out=tmp_path, overrides={"depth.source": "gt"}, plots=False, progress=False,
                       preset="fast")
    assert summ["preset"] == "fast" and json.loads((tmp_path / "summary.json").read_text())["preset"] == "fast"
    assert "fast preset" in summ["methods"]["lvo"]["skipped"]
    assert summ["methods"]["fused"]["per_frame"]["trans_err_m"] < 0.05
