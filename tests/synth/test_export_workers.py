"""Parallel export (worker processes) writes exactly what a single process writes."""
from __future__ import annotations

from hybrid_vo.synth.export import export_sequence


def test_two_workers_match_one(tmp_path):
    one = export_sequence("09", tmp_path / "one", n_frames=6, size=(64, 32), seed=1, moving_cars=2,
                          progress=False, workers=1)
    two = export_sequence("09", tmp_path / "two", n_frames=6, size=(64, 32), seed=1, moving_cars=2,
                          progress=False, workers=2)
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file())
    assert len(files) > 30
    assert files == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file())
    for rel in files:
        assert (one / rel).read_bytes() == (two / rel).read_bytes(), rel
