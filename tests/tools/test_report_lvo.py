"""tools/report_lvo.py: the depth-scale elasticity of a model's step length."""
from types import SimpleNamespace

import numpy as np
import pytest

class _PowerLaw:
    """A stand-in predictor whose step length is (depth scale)^alpha times the flow's size."""

    def __init__(self, alpha):
        self.alpha = alpha

    def predict_batch(self, flow, invd_k, invd_k1):
        scale = 1.0 / np.mean(invd_k, axis=(1, 2))            # the depth's scale per pair
        T = np.tile(np.eye(4), (len(flow), 1, 1))
        T[:, 2, 3] = np.abs(flow).mean(axis=(1, 2, 3)) * scale ** self.alpha
        return SimpleNamespace(T_rel=T)


@pytest.mark.parametrize("alpha", [0.0, 0.12, 1.0])
def test_depth_scale_elasticity_recovers_the_power(alpha, load_tool):
    rng = np.random.default_rng(0)
    flow = rng.normal(0, 3, (5, 4, 6, 2)).astype(np.float32)
    invd = rng.uniform(0.05, 0.2, (5, 4, 6)).astype(np.float32)
    e = load_tool("report_lvo").depth_scale_elasticity(_PowerLaw(alpha), flow, invd, invd)
    assert e == pytest.approx(alpha, abs=1e-5)
