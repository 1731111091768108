"""hybrid_vo.reproduce.curve (``hybrid-vo train curve``): resumable learning-curve points."""
from __future__ import annotations

import json

import pytest


def test_learning_curve_points_resume_and_plot(tmp_path):
    """A curve's rows are written after each point; a rerun with the same steps measures only
    the points missing (an interrupted curve keeps its finished points), other steps redo all."""
    from hybrid_vo.reproduce.curve import plot_curve, run_points

    path = tmp_path / "depth_curve.json"
    calls = []

    def measure(p):
        calls.append(p)
        if p == 50:
            raise KeyboardInterrupt
        return {"abs_rel": 0.5 if p == "shipped" else 1.0 / float(p), "abs_rel_median_scaled": 0.4}

    with pytest.raises(KeyboardInterrupt):
        run_points(path, 10, ["shipped", 20, 50], measure)
    assert [r["pairs"] for r in json.loads(path.read_text())] == ["shipped", 20]
    calls.clear()

    def measure2(p):
        calls.append(p)
        return {"abs_rel": 0.6 if p == "shipped" else 0.01 * float(p), "abs_rel_median_scaled": 0.3}

    rows = run_points(path, 10, ["shipped", 20, 50], measure2)
    assert calls == [50]
    assert [r["abs_rel"] for r in rows] == [0.5, 0.05, 0.5]
    assert json.loads(path.read_text()) == rows
    calls.clear()
    run_points(path, 20, ["shipped", 20], measure2)
    assert calls == ["shipped", 20]
    plot_curve(rows, "depth", tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 1000


@pytest.mark.parametrize("args, message", [(["wings"], "depth or lvo"), (["depth", "--steps", "0"], "--steps"),
                                           (["depth", "--counts", "20,33"], "not [33]"),
                                           (["lvo", "--counts", "a"], "--counts")])
def test_train_curve_refuses_bad_options_before_training(args, message, capsys, tmp_path):
    from cli_helpers import run

    code, _, err = run(["train", "curve", *args, "--out", str(tmp_path / "c")], capsys)
    assert code == 2 and message in err and not (tmp_path / "c").exists()
