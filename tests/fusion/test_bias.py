"""Online bias alignment of a stream to a reference (hybrid_vo.fusion.bias) and its use in
the pipeline's fusion (FusionConfig.lvo_align)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.fusion.bias import align_to_reference, apply_correction, correction_at, pair_bias
from hybrid_vo.fusion.nees import relative_pose_error
from hybrid_vo.geometry.se3 import perturb_pose
from hybrid_vo.geometry.se3 import accumulate, pose_from_xyz_euler, so3_exp, so3_log
from hybrid_vo.fusion.streams import align_lvo, fuse, lvo_aligner
from hybrid_vo.odometry.config import FusionConfig
from hybrid_vo.odometry.results import StreamResults

OFFSET = np.array([0.0, 0.004, 0.001])  # rad, a yaw-dominated rotation bias


def gt_motion(n: int, rng) -> np.ndarray:
    t = np.c_[rng.normal(0, 0.02, n), rng.normal(0, 0.01, n), 1.0 + rng.normal(0, 0.1, n)]
    e = np.c_[rng.normal(0, 0.002, n), rng.normal(0, 0.03, n), rng.normal(0, 0.002, n)]
    return pose_from_xyz_euler(t, e)


def biased(rel: np.ndarray, rng, scale: float, offset: np.ndarray, sr: float, st: float):
    """rel with rotation pre-multiplied by Exp(offset), translation times scale, noise."""
    out = []
    for T in rel:
        T2 = perturb_pose(T, np.r_[rng.normal(0, sr, 3), rng.normal(0, st, 3)])
        T2[:3, :3] = so3_exp(offset) @ T2[:3, :3]
        T2[:3, 3] *= scale
        out.append(T2)
    return np.stack(out)


def test_alignment_recovers_a_constant_scale_and_rotation_bias():
    rng = np.random.default_rng(0)
    rel = gt_motion(120, rng)
    ref = biased(rel, rng, 1.0, np.zeros(3), 0.001, 0.01)
    src = biased(rel, rng, 0.8, OFFSET, 0.001, 0.01)
    ok = np.ones(len(rel), bool)
    T, _, al = align_to_reference(src, ok, ref, ok, window=40)
    assert np.all(al.scale[:5] == 1.0) and np.all(al.rotation[:5] == 0.0)   # min_pairs
    np.testing.assert_allclose(al.scale[20:], 1.0 / 0.8, rtol=0.02)
    np.testing.assert_allclose(al.rotation[20:], np.tile(-OFFSET, (100, 1)), atol=1e-3)
    e_before = relative_pose_error(src[20:], rel[20:])
    e_after = relative_pose_error(T[20:], rel[20:])
    assert np.abs(e_after[:, 3:]).mean() < 0.3 * np.abs(e_before[:, 3:]).mean()
    assert np.abs(e_after[:, :3]).mean() < 0.5 * np.abs(e_before[:, :3]).mean()


def test_alignment_is_causal_and_ignores_failed_pairs():
    rng = np.random.default_rng(1)
    rel = gt_motion(60, rng)
    ref = biased(rel, rng, 1.0, np.zeros(3), 0.001, 0.01)
    src = biased(rel, rng, 0.9, OFFSET, 0.001, 0.01)
    ok_s, ok_r = np.ones(60, bool), np.ones(60, bool)
    _, _, al = align_to_reference(src, ok_s, ref, ok_r)
    later = ref.copy()
    later[30:, :3, 3] *= 5.0                              # the future changes ...
    _, _, al2 = align_to_reference(src, ok_s, later, ok_r)
    np.testing.assert_array_equal(al.scale[:31], al2.scale[:31])   # ... not the past
    bad = ref.copy()
    bad[::3, :3, 3] *= 100.0                              # garbage where the reference failed
    ok_bad = ok_r.copy()
    ok_bad[::3] = False
    _, _, al3 = align_to_reference(src, ok_s, bad, ok_bad)
    np.testing.assert_allclose(al3.scale[20:], 1.0 / 0.9, rtol=0.03)


def test_correction_scales_the_covariance_and_keeps_the_rotation_block():
    rng = np.random.default_rng(2)
    A = rng.normal(size=(6, 6))
    cov = A @ A.T + 6 * np.eye(6)
    T = gt_motion(1, rng)[0]
    T2, c2 = apply_correction(T, cov, 1.25, OFFSET)
    np.testing.assert_allclose(T2[:3, 3], 1.25 * T[:3, 3])
    np.testing.assert_allclose(so3_log(T2[:3, :3] @ T[:3, :3].T), OFFSET, atol=1e-12)
    np.testing.assert_allclose(c2[:3, :3], cov[:3, :3])
    np.testing.assert_allclose(c2[3:, 3:], 1.5625 * cov[3:, 3:])
    np.testing.assert_allclose(c2[:3, 3:], 1.25 * cov[:3, 3:])
    ratio, offset = pair_bias(T[None], [True], T2[None], [True])
    s, w, used = correction_at(ratio, offset, 1, min_pairs=1)
    assert used == 1 and s == pytest.approx(1.25) and np.allclose(w, OFFSET)
    with pytest.raises(ValueError, match="must both be"):
        pair_bias(T[None], [True], np.stack([T, T]), [True, True])


def _streams(n: int, rng, lvo_scale: float = 0.8) -> tuple[StreamResults, np.ndarray]:
    rel = gt_motion(n, rng)
    r = StreamResults.empty(n, ("pnp", "lvo"))
    cp = np.diag([1e-3**2] * 3 + [0.05**2] * 3)
    cl = np.diag([1e-3**2] * 3 + [0.03**2] * 3)
    r.T["pnp"] = biased(rel, rng, 1.0, np.zeros(3), 1e-3, 0.05)
    r.T["lvo"] = biased(rel, rng, lvo_scale, OFFSET, 1e-3, 0.03)
    r.cov["pnp"], r.cov["lvo"] = np.tile(cp, (n, 1, 1)), np.tile(cl, (n, 1, 1))
    for s in r.ok:
        r.ok[s][:] = True
        r.status[s][:] = "ok"
    r.done = n
    return r, accumulate(rel)


def test_online_measurements_equal_the_batch_alignment():
    r, _ = _streams(80, np.random.default_rng(3))
    r.ok["pnp"][10:14] = False
    cfg = FusionConfig(lvo_align="scale", lvo_align_window=20)
    a = align_lvo(r, cfg, r.done)
    online = lvo_aligner(cfg, r.done)        # as the iSAM2 loop runs it: correct, then record
    for k in range(r.done):
        T, cov, _ = online.correct(k, r.T["lvo"][k], r.cov["lvo"][k])
        online.record(k, r.T["lvo"][k], r.ok["lvo"][k], r.T["pnp"][k], r.ok["pnp"][k])
        if k in (0, 3, 12, 40, 79):
            np.testing.assert_allclose(T, a.T["lvo"][k], atol=1e-12)
            np.testing.assert_allclose(cov, a.cov["lvo"][k], atol=1e-15)
    assert np.array_equal(r.T["lvo"], _streams(80, np.random.default_rng(3))[0].T["lvo"])  # input kept


def test_aligned_lvo_no_longer_pulls_the_fused_scale():
    r, gt = _streams(150, np.random.default_rng(4))
    length = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1).sum()
    errs = {}
    for mode in ("none", "scale_rotation"):
        g, _ = fuse(r, FusionConfig(lvo_align=mode), gt[0])
        est = g.optimize()
        errs[mode] = np.linalg.norm(np.diff(est[:, :3, 3], axis=0), axis=1).sum() / length - 1
    assert errs["none"] < -0.1                  # the biased L-VO (0.8) drags the scale down
    assert abs(errs["scale_rotation"]) < 0.02


def test_unknown_alignment_mode_is_refused():
    r, _ = _streams(10, np.random.default_rng(5))
    with pytest.raises(InputError, match="lvo_align"):
        align_lvo(r, dataclasses.replace(FusionConfig(), lvo_align="median"), 10)


def test_the_test_split_is_refused_for_tuning():
    from hybrid_vo.datasets.splits import FUSION_TUNING, refuse_test_split

    refuse_test_split(FUSION_TUNING)  # the worlds the fusion settings were chosen on
    with pytest.raises(InputError, match="05 belong to the test split"):
        refuse_test_split(["00", "05"])


def test_road_anchor_follows_a_lasting_bias_and_ignores_noise():
    from hybrid_vo.fusion.bias import road_anchor_scales

    rng = np.random.default_rng(0)
    M = 120
    T = np.tile(np.eye(4), (M, 1, 1))
    T[:, 2, 3] = 0.7                                       # PnP reads 30 % short ...
    road = np.exp(rng.normal(0.0, 0.08, M))                # ... the road 1 m, noisy
    road[::7] = np.nan                                     # and silent on some pairs
    s = road_anchor_scales(road, T, np.ones(M, bool), window=30, gate=0.2, min_pairs=10)
    assert np.all(s[:11] == 1.0)                           # too few earlier pairs yet
    np.testing.assert_allclose(s[40:], 1 / 0.7, rtol=0.05)
    # in domain (no lasting bias) the anchor stays out of the way
    T[:, 2, 3] = 1.0
    assert np.all(road_anchor_scales(road, T, np.ones(M, bool), 30, 0.2, 10) == 1.0)
    assert np.all(road_anchor_scales(road, T, np.ones(M, bool), 0, 0.2, 10) == 1.0)   # off


def test_fusion_rescales_pnp_and_its_skip_factors_by_the_anchor():
    import dataclasses

    from hybrid_vo.fusion.streams import fuse
    from hybrid_vo.odometry.config import FusionConfig

    n = 60
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 2, 3] = 0.7
    T2 = T.copy()
    T2[:, 2, 3] = 1.4
    cov = np.tile(np.diag([1e-6] * 3 + [1e-3] * 3), (n, 1, 1))
    Res = type("Res", (), {"done": n, "T": {"pnp": T, "pnp_s2": T2}, "cov": {"pnp": cov, "pnp_s2": cov},
                           "ok": {"pnp": np.ones(n, bool), "pnp_s2": np.ones(n, bool)},
                           "aux": {"road_length": np.ones(n + 1)}})
    cfg = dataclasses.replace(FusionConfig(), streams=("pnp",), robust="none", consistency_window=0,
                              road_anchor_window=20, road_anchor_gate=0.2, road_anchor_min_pairs=5)
    check: dict = {}
    P = fuse(Res, cfg, scales={"pnp": (1.0, 1.0), "pnp_s2": (1.0, 1.0)}, check=check)[0].optimize()
    assert check["road_anchor"]["rescaled_pairs"] >= 50
    assert check["road_anchor"]["median_scale"] == pytest.approx(1 / 0.7)
    step = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    np.testing.assert_allclose(step[:2], 0.7, rtol=0.02)   # before the anchor has support
    np.testing.assert_allclose(step[10:], 1.0, rtol=3e-3)  # PnP and its skip factors agree
    off = fuse(Res, dataclasses.replace(cfg, road_anchor_window=0), scales={"pnp": (1.0, 1.0), "pnp_s2": (1.0, 1.0)})
    step = np.linalg.norm(np.diff(off[0].optimize()[:, :3, 3], axis=0), axis=1)
    np.testing.assert_allclose(step, 0.7, rtol=1e-3)
