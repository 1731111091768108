"""The out-of-sample real benchmark: which depth weights may run on which clip, the reference
poses, pooling; and one real clip end to end (skipped without the development data)."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from hybrid_vo.errors import InputError
from hybrid_vo.eval.real_benchmark import (CLIPS, RAW_DRIVE, WithPoses, pair_scale_errors, pick_weights,
                                           pooled, select_clips, run_real_benchmark, training_clips)
from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS
from hybrid_vo.training.checkpoint import save_checkpoint


def _weights(path, **data):
    save_checkpoint(path, torch.nn.Linear(1, 1), config={"data": data})
    return str(path)


def test_training_clips_read_the_recipe_in_the_checkpoint(tmp_path):
    w = _weights(tmp_path / "w.pt", stereo=["02/2", "08/2/0:5"], mono=["8/2"], val=["09/2"],
                 raw_drives=[f"2011_09_26/{RAW_DRIVE}"])
    assert training_clips(w) == {"02", "08", "09", RAW_DRIVE}
    assert training_clips(_weights(tmp_path / "none.pt")) == set()


def test_the_shipped_depth_saw_every_development_clip():
    """Why the benchmark needs folds: the shipped recipe reads all of them."""
    assert {"01", "02", "08", "09", RAW_DRIVE} <= training_clips(DEFAULT_WEIGHTS)


def test_each_clip_gets_weights_that_never_saw_it(tmp_path):
    a = _weights(tmp_path / "a.pt", stereo=["02/2", "08/2"], val=["09/2"])
    b = _weights(tmp_path / "b.pt", stereo=["01/0"], raw_drives=[RAW_DRIVE])
    seen = {a: training_clips(a), b: training_clips(b)}
    by_name = {c.name: c for c in CLIPS}
    assert pick_weights(by_name["raw 0001"], [a, b], seen) == (a, True)
    assert pick_weights(by_name["01"], [a, b], seen) == (a, True)
    assert pick_weights(by_name["09"], [a, b], seen) == (b, True)
    assert pick_weights(by_name["09"], [a], seen) == (a, False)      # in-sample, said so


def test_clips_are_selected_by_table_name_or_sequence_id():
    assert select_clips(None) == CLIPS and select_clips(" ") == CLIPS
    assert [c.name for c in select_clips("raw 0001, 01,01")] == ["raw 0001", "01"]
    assert [c.name for c in select_clips(RAW_DRIVE + ",09")] == ["raw 0001", "09"]
    with pytest.raises(InputError, match="unknown clip '03'"):
        select_clips("01,03")


def test_pooled_error_counts_only_out_of_sample_clips():
    clips = {"x": {"out_of_sample": True, "methods": {"pnp": {"errors": [0.1, -0.1]}}},
             "y": {"out_of_sample": False, "methods": {"pnp": {"errors": [0.5]}}}}
    p = pooled(clips, ["pnp", "fused"])
    assert p["pnp"] == {"pairs": 2, "scale_err_pct": pytest.approx(10.0)}
    assert p["fused"] == {"pairs": 0, "scale_err_pct": None}


def test_pair_scale_errors_skip_standing_still():
    ref = np.tile(np.eye(4), (4, 1, 1))
    ref[:, 2, 3] = [0.0, 1.0, 1.0, 3.0]       # moves 1 m, stands, moves 2 m
    est = ref.copy()
    est[:, 2, 3] = [0.0, 1.1, 1.1, 2.9]
    np.testing.assert_allclose(pair_scale_errors(ref, est), [0.1, -0.1])


def test_reference_poses_must_match_the_frames():
    class Seq:
        name = "s"

        def __len__(self):
            return 3

    with pytest.raises(InputError, match="2 reference poses for 3 frames"):
        WithPoses(Seq(), np.tile(np.eye(4), (2, 1, 1)))
    seq = WithPoses(Seq(), np.tile(np.eye(4), (3, 1, 1)))
    assert seq.name == "s" and seq.poses.shape == (3, 4, 4)


def test_benchmark_on_a_real_clip(kitti_root, tmp_path):
    clip = [c for c in CLIPS if c.name == "09"]
    cfg = tmp_path / "no_adapt.yaml"       # the benchmark's mechanics; adaptation has its own tests
    cfg.write_text("depth:\n  adapt:\n    enabled: false\n")
    res = run_real_benchmark(kitti_root.parent, [str(DEFAULT_WEIGHTS)], tmp_path, methods=["pnp", "stereo"],
                             clips=clip, config=str(cfg))
    row = res["clips"]["09"]
    assert row["out_of_sample"] is False                 # the shipped depth validated on 09
    assert res["pooled"]["pnp"]["pairs"] == 0            # ... so nothing is pooled
    assert row["pairs"] == 9 and len(row["methods"]["pnp"]["errors"]) == 9
    assert row["methods"]["stereo"]["scale_err_pct"] < 10.0
    # the bundle-adjusted reference against the recorded poses of 09
    assert res["reference_accuracy"]["09"]["mean_abs_pct"] < 4.0
    assert (tmp_path / "real.md").read_text().count("| 09 |") == 1
    assert (tmp_path / "reference" / "09_stereo_ba.txt").is_file()


def test_benchmark_refuses_a_root_without_kitti(tmp_path):
    with pytest.raises(InputError, match="kitti"):
        run_real_benchmark(tmp_path, [str(DEFAULT_WEIGHTS)], tmp_path / "out")
