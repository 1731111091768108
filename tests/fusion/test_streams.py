"""hybrid_vo.fusion.streams: a stream's covariance scaled per block."""
from __future__ import annotations

import numpy as np


def test_scale_cov_scales_blocks_and_keeps_correlation():
    from hybrid_vo.fusion.streams import scale_cov

    A = np.random.default_rng(0).normal(size=(6, 6))
    C = A @ A.T + 6 * np.eye(6)
    S = scale_cov(C, (4.0, 9.0))
    np.testing.assert_allclose(S[:3, :3], 4 * C[:3, :3])
    np.testing.assert_allclose(S[3:, 3:], 9 * C[3:, 3:])
    np.testing.assert_allclose(S[:3, 3:], 6 * C[:3, 3:])
    corr = lambda M: M / np.sqrt(np.outer(np.diag(M), np.diag(M)))
    np.testing.assert_allclose(corr(S), corr(C))
