"""Covariance consistency check: windowed NEES against the fused solution, inflation, refit."""
from __future__ import annotations

import dataclasses

import numpy as np

from hybrid_vo.fusion.consistency import CHI2_6_MEDIAN, factor_nees, relative_of, windowed_inflation
from hybrid_vo.geometry.se3 import make_pose, rot_y


def test_a_calibrated_stream_is_left_alone():
    rng = np.random.default_rng(0)
    v = rng.chisquare(6, 400)
    assert np.all(windowed_inflation(v, window=30, gate=2.0) == 1.0)


def test_an_overconfident_stretch_is_inflated_by_its_excess():
    rng = np.random.default_rng(1)
    v = rng.chisquare(6, 300)
    v[100:200] *= 25.0                               # covariance 25x too small there
    f = windowed_inflation(v, window=20, gate=2.0)
    assert np.all(f[:85] == 1.0) and np.all(f[215:] == 1.0)
    assert 15.0 < np.median(f[110:190]) < 40.0


def test_single_gross_failures_do_not_inflate_their_neighbours():
    rng = np.random.default_rng(2)
    v = rng.chisquare(6, 200)
    v[::25] = 1e6                                    # the robust kernel's business
    assert np.all(windowed_inflation(v, window=20, gate=2.0) == 1.0)


def test_window_zero_is_off():
    assert np.all(windowed_inflation(np.full(10, 1e3), window=0, gate=2.0) == 1.0)


def test_factor_nees_against_the_fused_relative_poses():
    poses = np.stack([make_pose(rot_y(0.01 * k), [0.0, 0.0, 1.0 * k]) for k in range(4)])
    rel = relative_of(poses, np.arange(3), np.arange(1, 4))
    cov = np.tile(np.diag([1e-4] * 3 + [1e-2] * 3), (3, 1, 1))
    assert np.allclose(factor_nees(rel, cov, rel), 0.0)
    off = rel.copy()
    off[:, 2, 3] += 0.1                              # 1 sigma along z
    np.testing.assert_allclose(factor_nees(off, cov, rel), 1.0, rtol=1e-6)
    assert factor_nees(np.zeros((0, 4, 4)), np.zeros((0, 6, 6)), np.zeros((0, 4, 4))).shape == (0,)


def test_fuse_inflates_the_stream_that_disagrees():
    """Three streams of 60 pairs claiming the same covariance: two right, one 30 % long over
    pairs 20-39. The check inflates the long one there (a majority decides: with two streams
    alone both sit equally far from their compromise) and the fused lengths follow the two."""
    from hybrid_vo.fusion.streams import fuse
    from hybrid_vo.odometry.config import FusionConfig

    n = 60
    T = np.tile(make_pose(np.eye(3), [0.0, 0.0, 1.0]), (n, 1, 1))
    bad = T.copy()
    bad[20:40, 2, 3] = 1.3
    cov = np.tile(np.diag([1e-6] * 3 + [1e-3] * 3), (n, 1, 1))

    Res = type("Res", (), {"done": n, "T": {"pnp": T, "lvo": T.copy(), "road": bad},
                           "cov": {"pnp": cov, "lvo": cov, "road": cov},
                           "ok": {s: np.ones(n, bool) for s in ("pnp", "lvo", "road")}})

    base = dataclasses.replace(FusionConfig(), streams=("pnp", "lvo", "road"), robust="none", lvo_align="none",
                               consistency_window=0)
    scales = {s: (1.0, 1.0) for s in ("pnp", "lvo", "road")}
    step = lambda P: np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    plain = fuse(Res, base, scales=scales)[0].optimize()
    assert abs(np.mean(step(plain)[22:38]) - 1.1) < 0.01           # a third of the way
    check: dict = {}
    cfgc = dataclasses.replace(base, consistency_window=10, consistency_gate=2.0)
    fixed = fuse(Res, cfgc, scales=scales, check=check)[0].optimize()
    assert np.mean(step(fixed)[22:38]) < 1.03                        # the two honest streams win
    assert np.all(np.abs(step(fixed)[:15] - 1.0) < 1e-3)             # and nothing moves elsewhere
    assert check["road"]["inflated"] >= 15 and check["pnp"]["inflated"] == check["lvo"]["inflated"] == 0
    assert check["road"]["nees_mean_before"] > 2 * CHI2_6_MEDIAN
    assert check["road"]["nees_mean_after"] < check["road"]["nees_mean_before"] / 3
