"""hybrid_vo.bench.synth (``hybrid-vo bench synth``): render and export speed."""
from __future__ import annotations

import json

import pytest

from cli_helpers import run


def test_bench_synth_renders_and_exports(capsys, tmp_path):
    pytest.importorskip("open3d")
    out = tmp_path / "bench.json"
    code, stdout, _ = run(["bench", "synth", "--sizes", "160x48", "--runs", "1", "--frames", "2",
                           "--export-frames", "3", "--workers", "1", "--json-out", str(out)], capsys)
    assert code == 0 and "render    160x48" in stdout
    res = json.loads(out.read_text())
    (r,), (e,) = res["render"], res["export"]
    assert r["frames_per_run"] == 2 and r["render_fps_wall"] > 0 and r["triangles"] > 1000
    assert e["export_frames"] == 3 and e["export_fps_wall"] > 0


def test_bench_synth_refuses_bad_options(capsys):
    code, _, err = run(["bench", "synth", "--runs", "0"], capsys)
    assert code == 2 and "--runs" in err
