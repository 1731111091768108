"""hybrid_vo.bench.release (``hybrid-vo bench release``): the release tree is the revision's tracked files (extracted once),
the runs alternate release / checkout after a warm-up of each, and the ratio is the median of
the per-round ratios; a revision that is no commit is refused."""
from __future__ import annotations

import json
import subprocess

import pytest

from cli_helpers import run
from hybrid_vo.errors import InputError
from hybrid_vo.bench import release as bench


def test_release_tree_is_the_revision_extracted_once(tmp_path):
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=bench.REPO, capture_output=True, text=True)
    if head.returncode != 0:
        pytest.skip("not a git checkout")
    tree, sha = bench.release_tree("HEAD", tmp_path)
    assert sha == head.stdout.strip() and (tree / "hybrid_vo" / "pipeline.py").is_file()
    assert not (tree / ".git").exists() and not list(tmp_path.glob(".*"))   # no half-extracted tree left
    stamp = (tree / "hybrid_vo" / "pipeline.py").stat().st_mtime_ns
    assert bench.release_tree(sha[:10], tmp_path) == (tree, sha)               # reused, not extracted again
    assert (tree / "hybrid_vo" / "pipeline.py").stat().st_mtime_ns == stamp
    with pytest.raises(InputError, match="no commit"):
        bench.release_tree("no-such-revision-xyz", tmp_path)


def test_runs_alternate_and_the_ratio_is_per_round(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench, "release_tree", lambda rev, trees: (tmp_path / "rel", "ab" * 20))
    order, walls = [], iter([9.0, 9.0, 4.0, 2.0, 6.0, 2.0, 3.0, 3.0])   # warm-up, then 3 rounds

    def fake_run(cmd, tree, log):
        side = "release" if tree == tmp_path / "rel" else "fast"
        order.append(side)
        out = tmp_path / "out" / side
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(json.dumps({"n_frames": 30}))
        assert ("--preset" in cmd) == (side == "fast")           # the preset is the checkout's only
        return {"wall_s": next(walls), "cpu_s": 1.0}

    monkeypatch.setattr(bench, "timed_run", fake_run)
    code, stdout, _ = run(["bench", "release", "--rev", "v0", "--runs", "3", "--preset", "fast",
                           "--out", str(tmp_path / "out")], capsys)
    assert code == 0
    assert order == ["release", "fast"] * 4
    res = json.loads((tmp_path / "out" / "bench.json").read_text())
    assert res["median_wall_s"] == {"release": 4.0, "fast": 2.0}
    assert res["speedup_median_of_rounds"] == {"fast": pytest.approx(2.0)}    # rounds: 2.0, 3.0, 1.0
    assert res["machine"]["cores"] >= 1
    assert "2.00x" in stdout
    code, _, err = run(["bench", "release", "--rev", "v0", "--runs", "2"], capsys)
    assert code == 2 and "--runs must be at least 3" in err


def test_several_presets_share_the_release_runs(tmp_path, monkeypatch):
    monkeypatch.setattr(bench, "release_tree", lambda rev, trees: (tmp_path / "rel", "cd" * 20))
    order, wall = [], {"release": 6.0, "fast": 2.0, "accurate": 12.0}

    def fake_run(cmd, tree, log):
        side = "release" if tree == tmp_path / "rel" else cmd[cmd.index("--preset") + 1]
        order.append(side)
        (tmp_path / "out" / side).mkdir(parents=True, exist_ok=True)
        (tmp_path / "out" / side / "summary.json").write_text(json.dumps({"n_frames": 12}))
        return {"wall_s": wall[side], "cpu_s": 1.0}

    monkeypatch.setattr(bench, "timed_run", fake_run)
    res = bench.bench_release(bench.ReleaseBench("v0", presets=("fast", "accurate")), tmp_path / "out")
    assert order == ["release", "fast", "accurate"] * 4
    assert res == json.loads((tmp_path / "out" / "bench.json").read_text())
    assert res["speedup_median_of_rounds"] == {"fast": pytest.approx(3.0), "accurate": pytest.approx(0.5)}
    assert res["median_fps"]["fast"] == pytest.approx(6.0)


def test_each_run_starts_from_an_empty_output_folder(tmp_path):
    """compare resumes from OUT/_state: a timed run into a used folder would time the resume."""
    import sys

    out = tmp_path / "o"
    (out / "_state").mkdir(parents=True)
    probe = "import pathlib, sys; p = pathlib.Path(sys.argv[2]); sys.exit(3 if p.exists() else 0)"
    with open(tmp_path / "log", "w") as log:
        r = bench.timed_run([sys.executable, "-c", probe, "--out", str(out)], tmp_path, log)
        assert r["wall_s"] > 0 and not out.exists()
        with pytest.raises(InputError, match="exited 3"):
            bench.timed_run([sys.executable, "-c", "import sys; sys.exit(3)", "--out", str(out)], tmp_path, log)
