"""Accuracy of the default configuration: ``hybrid-vo compare`` with no config and no overrides
(learned depth from the shipped weights, the shipped L-VO, the road stream, GNC fusion), scored
on the fused trajectory's per-pair errors (summary.json methods.fused.per_frame:
scale_err_pct = mean | |t_est| / |t_gt| - 1 | over pairs, rot_err_deg = mean rotation error
per pair).

The bounds are regression guards for the shipped networks and defaults, not figures of merit:
each sits about 30 % above what today's main measures and below what a visibly degraded
configuration gives (a camera height 15 % off; PnP instead of the essential-matrix mode on the
synthetic world's rotation). With the current depth the road stream is all but out of the
fusion and GNC changes little on these clips, so turning either off is no longer a
degradation here (measured below). Re-measure the bounds when the shipped weights or the
fusion defaults change (commands in each comment) and keep them under the degraded figures.
"""
from __future__ import annotations

import json


from cli_helpers import run

# --- synthetic test-split world 07, frames 40-99 (52 m, after the start-up acceleration) ---
# measured with the depth weights of commit cfb2209 and the road / fusion defaults chosen for
# them (docs/decisions.md): fused scale_err_pct 5.85, rot_err_deg 0.0265
#   run_compare("07", sequence=open_synthetic_sequence("07", frames=(40, 100)), out=...)
#   (= hybrid-vo compare --seq 07 --frames 40:100 with no KITTI root)
# degraded (same clip): road.camera_height_m 1.40 19.35 / 0.0266; pnp.method pnp 6.17 / 0.0842;
#   not degradations here: road.enabled false 3.96 / 0.0265, fusion.robust none 5.83 / 0.0268
SYNTH_WORLD, SYNTH_FRAMES = "07", (40, 100)
SYNTH_MAX_SCALE_ERR_PCT = 7.6
SYNTH_MAX_ROT_ERR_DEG = 0.035

# --- real KITTI 01, grey camera 0 (stereo partner 1), frames 0-50 (52 m) ---
# measured with the same weights and defaults: fused scale_err_pct 6.16, rot_err_deg 0.0867;
# with depth.adapt (on for real data since 2026-12-25) 4.56 / 0.0781
#   hybrid-vo compare --seq 01 --root ../shared/data/kitti --camera 0 --frames 0:51
# degraded: road.camera_height_m 1.40 16.28 / 0.0981; not degradations here: road.enabled
#   false 5.97 / 0.0858, fusion.robust none 7.41 / 0.0920, pnp.method pnp 4.71 / 0.0989
KITTI_SEQ, KITTI_CAMERA, KITTI_FRAMES = "01", 0, "0:51"
KITTI_MAX_SCALE_ERR_PCT = 8.0
KITTI_MAX_ROT_ERR_DEG = 0.113


def _fused(summary: dict) -> dict:
    """The fused method's per-pair errors, after checking the run took the default path."""
    assert summary["depth_source"] == "learned"  # the shipped depth, not the SGBM fallback
    for stream in ("pnp", "lvo", "road", "fused"):
        assert "skipped" not in summary["methods"][stream], (stream, summary["notes"])
    return summary["methods"]["fused"]["per_frame"]


def test_default_config_is_accurate_on_a_synthetic_world(tmp_path, monkeypatch):
    """The defaults on synthetic world 07, frames 40-99: the fused per-pair scale and rotation
    errors stay under the bounds above (the world is rendered into this test's own cache)."""
    from hybrid_vo.datasets.factory import open_synthetic_sequence
    from hybrid_vo.eval.compare import run_compare

    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    seq = open_synthetic_sequence(SYNTH_WORLD, frames=SYNTH_FRAMES, size=(320, 96))
    summary = run_compare(SYNTH_WORLD, sequence=seq, out=tmp_path / "o", plots=False, progress=False)
    assert summary["source"] == "synthetic" and summary["n_frames"] == SYNTH_FRAMES[1] - SYNTH_FRAMES[0]
    assert not (tmp_path / "o" / "_state" / "depth_adapt").exists()     # synthetic: not adapted
    assert "depth_adapt" not in summary
    err = _fused(summary)
    assert err["scale_err_pct"] < SYNTH_MAX_SCALE_ERR_PCT, err
    assert err["rot_err_deg"] < SYNTH_MAX_ROT_ERR_DEG, err


def test_default_config_is_accurate_on_a_real_kitti_clip(kitti_root, tmp_path, capsys):
    """``hybrid-vo compare`` with no --config on KITTI 01 grey, frames 0-50: the fused per-pair
    scale and rotation errors stay under the bounds above."""
    code, _, err = run(["compare", "--seq", KITTI_SEQ, "--root", str(kitti_root), "--camera", str(KITTI_CAMERA),
                        "--frames", KITTI_FRAMES, "--out", str(tmp_path / "o"), "--no-plots"], capsys)
    assert code == 0, err
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["source"] == "kitti" and summary["frames"] == [0, 50]
    assert (tmp_path / "o" / "_state" / "depth_adapt" / "weights.pt").is_file()   # real: depth adapted
    adapt = summary["depth_adapt"]
    assert adapt["steps"] == 200 and adapt["seconds"] > 0 and adapt["blocks"] == 1
    assert adapt["weights"] == "_state/depth_adapt/weights.pt"   # relative to the output folder
    assert 0.9 < adapt["height_ratio_after"] < 1.1          # the camera height anchors the scale
    errs = _fused(summary)
    assert errs["scale_err_pct"] < KITTI_MAX_SCALE_ERR_PCT, errs
    assert errs["rot_err_deg"] < KITTI_MAX_ROT_ERR_DEG, errs
