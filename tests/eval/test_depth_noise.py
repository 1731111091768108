"""hybrid_vo.eval.depth_noise (``hybrid-vo eval depth-noise``): a frame's depth error splits into
its scale and its smooth shape, and the command measures both on a synthetic world."""
from __future__ import annotations

import json

import numpy as np
import pytest

from cli_helpers import run
from hybrid_vo.errors import InputError
from hybrid_vo.eval.depth_noise import frame_error, parse_window


def _depth(h=96, w=320):
    return np.linspace(3.0, 40.0, h * w, dtype=np.float32).reshape(h, w)


def test_a_global_scale_is_scale_not_shape():
    gt = _depth()
    s, shape = frame_error(gt * np.float32(np.exp(0.1)), gt)
    assert s == pytest.approx(0.1, abs=1e-4) and shape < 1e-4


def test_a_smooth_field_is_shape():
    gt = _depth()
    field = np.exp(0.2 * np.sin(np.linspace(0, 2 * np.pi, gt.shape[1])))[None, :].astype(np.float32)
    s, shape = frame_error(gt * field, gt)
    assert abs(s) < 0.05 and 0.08 < shape < 0.16     # std of 0.2 sin: 0.141, box-filtered a little less


def test_too_few_valid_pixels_give_no_figure():
    gt = np.zeros((96, 320), np.float32)
    gt[:5, :5] = 10.0
    assert frame_error(gt.copy(), gt) is None


def test_windows_parse_and_bad_ones_name_the_option():
    assert parse_window("08:1:120:813") == ("08", 1, 120, 813) and parse_window("0:0:30") == ("00", 0, 30, 0)
    for bad in ("08:1", "08:1:x", "08:1:1", "08:1:10:-2", "08:1:10:2:3"):
        with pytest.raises(InputError, match="--synth"):
            parse_window(bad)


def test_eval_depth_noise_on_a_synthetic_world(capsys, tmp_path):
    pytest.importorskip("open3d")
    out = tmp_path / "noise.json"
    code, stdout, _ = run(["eval", "depth-noise", "--synth", "00:7:4", "--out", str(out)], capsys)
    assert code == 0
    res = json.loads(out.read_text())
    assert res == json.loads(stdout) and list(res) == ["synthetic 00:7:4"]
    r = res["synthetic 00:7:4"]
    assert r["frames"] == 4
    for k in ("raw", "road"):
        assert 0 < r[k]["shape_std"] < 1.0 and r[k]["log_scale_std"] >= 0


def test_real_clips_need_a_root(capsys, tmp_path):
    code, _, err = run(["eval", "depth-noise", "--real", "00/2", "--out", str(tmp_path / "x.json")], capsys)
    assert code == 2 and "--root" in err
