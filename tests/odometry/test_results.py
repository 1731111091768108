"""hybrid_vo.odometry.results: the per-pair results a run checkpoints and resumes from."""
from __future__ import annotations

import numpy as np

from hybrid_vo.odometry.results import StreamResults


def test_stream_results_roundtrip(tmp_path):
    r = StreamResults.empty(3)
    r.T["pnp"][1] = np.diag([1.0, 1, 1, 1])
    r.ok["pnp"][1] = True
    r.status["pnp"][1] = "ok"
    r.done = 2
    meta = {"n_pairs": 3, "sequence": "x"}
    r.save(tmp_path / "s.npz", meta)
    back = StreamResults.load(tmp_path / "s.npz", meta)
    assert back.done == 2 and back.ok["pnp"][1] and back.status["pnp"][1] == "ok"


def test_checkpoint_without_wall_times_still_loads(tmp_path):
    r = StreamResults.empty(2)
    r.done = 1
    meta = {"n_pairs": 2}
    r.save(tmp_path / "s.npz", meta)
    z = dict(np.load(tmp_path / "s.npz"))
    del z["wall"]  # written before the wall times were recorded
    np.savez(tmp_path / "old.npz", **z)
    back = StreamResults.load(tmp_path / "old.npz", meta)
    assert back.done == 1 and back.wall.shape == (2,) and np.isnan(back.wall).all()
