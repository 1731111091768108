"""``hybrid-vo eval lvo`` (hybrid_vo.eval.lvo_report): the depth-scale elasticity of a model's
step length, a short report end to end, and bad options exit 2 naming the option."""
from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from cli_helpers import run
from hybrid_vo.eval.lvo_report import depth_scale_elasticity


class _PowerLaw:
    """A stand-in predictor whose step length is (depth scale)^alpha times the flow's size."""

    def __init__(self, alpha):
        self.alpha = alpha

    def predict_batch(self, flow, invd_k, invd_k1):
        scale = 1.0 / np.mean(invd_k, axis=(1, 2))            # the depth's scale per pair
        T = np.tile(np.eye(4), (len(flow), 1, 1))
        T[:, 2, 3] = np.abs(flow).mean(axis=(1, 2, 3)) * scale ** self.alpha
        return SimpleNamespace(T_rel=T)


@pytest.mark.parametrize("alpha", [0.0, 0.12, 1.0])
def test_depth_scale_elasticity_recovers_the_power(alpha):
    rng = np.random.default_rng(0)
    flow = rng.normal(0, 3, (5, 4, 6, 2)).astype(np.float32)
    invd = rng.uniform(0.05, 0.2, (5, 4, 6)).astype(np.float32)
    e = depth_scale_elasticity(_PowerLaw(alpha), flow, invd, invd)
    assert e == pytest.approx(alpha, abs=1e-5)


def test_a_short_report_writes_every_file(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "out"
    code, md, err = run(["eval", "lvo", "--seqs", "5", "--frames", "6", "--flow", "gt", "--variants", "3d",
                         "--threads", "1", "--out", str(out)], capsys)
    assert code == 0, err
    rep = json.loads((out / "report.json").read_text())
    assert rep["sequences"] == ["05"] and list(rep["results"]) == ["3d"]     # no training worlds cached
    assert set(rep["depth_scale_elasticity"]["3d"]) == {"05"} and rep["nees"]["3d"]["dof"] == 6
    assert np.loadtxt(out / "3d_05.txt").shape == (6, 12)
    assert (out / "traj_05.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "report.md").read_text() + "\n" == md and "| 05 | 6 |" in md


def test_the_default_sequences_are_the_paper_test_split():
    from hybrid_vo.cli.eval_lvo import PAPER_TEST
    from hybrid_vo.datasets.splits import PAPER_TEST as SPLIT

    assert PAPER_TEST == ",".join(SPLIT)


@pytest.mark.parametrize("argv, named", [
    (["--depth-noise", "0.05"], "--depth-noise"), (["--depth", "lidar"], "--depth"), (["--flow", "raft"], "--flow"),
    (["--seqs", "5,x"], "--seqs"), (["--frames", "1"], "--frames"), (["--model", "3d"], "--model"),
    (["--model", "3d=/nowhere/lvo.pt"], "/nowhere/lvo.pt"), (["--variants", "3d,4d"], "--variants"),
])
def test_a_bad_option_exits_2_naming_it(argv, named, capsys):
    code, _, err = run(["eval", "lvo", *argv], capsys)
    assert code == 2 and named in err and len(err.strip().splitlines()) == 1, err
