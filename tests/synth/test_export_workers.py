"""Parallel export (worker processes) writes exactly what a single process writes."""
from __future__ import annotations

from hybrid_vo.synth.export import export_sequence
from hybrid_vo.synth.trajectory import generate_trajectory


def test_two_workers_match_one(tmp_path):
    # a short given trajectory: a small world, so the two workers start quickly
    traj = generate_trajectory("09", 40, seed=1)
    one = export_sequence("09", tmp_path / "one", n_frames=6, size=(64, 32), seed=1, moving_cars=200,
                          trajectory=traj, progress=False, workers=1)
    two = export_sequence("09", tmp_path / "two", n_frames=6, size=(64, 32), seed=1, moving_cars=200,
                          trajectory=traj, progress=False, workers=2)
    files = sorted(p.relative_to(one) for p in one.rglob("*") if p.is_file())
    assert len(files) > 30
    assert files == sorted(p.relative_to(two) for p in two.rglob("*") if p.is_file())
    for rel in files:
        assert (one / rel).read_bytes() == (two / rel).read_bytes(), rel
