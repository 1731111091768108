"""hybrid_vo.frontend.flow_train: training pairs over frame skips, and a loss that leaves out the
pixels whose exact flow is unknown."""
from __future__ import annotations

import numpy as np
import pytest

from hybrid_vo.frontend.flow_train import _levels, synth_flow_samples


class _World:
    """Three frames; every point moves 2 px right a frame (the flow leaves the view at the edge)."""

    def __init__(self, h=16, w=24):
        self.h, self.w = h, w

    def __len__(self):
        return 3

    def image(self, i):
        return np.full((self.h, self.w, 3), 10 * i, np.uint8)

    def flow(self, i):
        f = np.zeros((self.h, self.w, 2), np.float32)
        f[..., 0] = 2.0
        return f


def test_frame_skips_give_composed_pairs():
    one = synth_flow_samples(_World(), (1,))
    both = synth_flow_samples(_World(), (1, 2))
    assert len(one) == 2 and len(both) == 3
    skip = both[-1]
    assert skip["img2"].max() == pytest.approx(20 / 255)            # frame 0 -> frame 2
    u = skip["flow"][0]
    assert np.allclose(u[:, :-3], 4.0) and np.isnan(u[:, -2:]).all()   # 2 + 2 px; unknown at the edge


def test_levels_pool_the_known_pixels_only():
    torch = pytest.importorskip("torch")
    gt = torch.full((1, 2, 8, 8), 3.0)
    assert _levels(gt, [gt, torch.zeros(1, 2, 4, 4)])[1][1] is None    # all known: the plain pooling
    gt[:, :, :, 6:] = float("nan")
    (g0, v0), (g1, v1) = _levels(gt, [gt, torch.zeros(1, 2, 4, 4)])
    assert torch.isfinite(g0).all() and v0[0, 0, :, 6:].sum() == 0 and v0[0, 0, :, :6].all()
    assert torch.allclose(g1[..., :3], torch.tensor(3.0))            # pooled over the known pixels
    assert v1[0, 0, :, 3].sum() == 0                                  # a coarse pixel that is all unknown
