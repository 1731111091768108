"""The road normal's angles (hybrid_vo.road.normal)."""
from __future__ import annotations

import pytest

from hybrid_vo.road import normal_from_pitch


@pytest.mark.parametrize("pitch, roll", [(-0.012, 0.0), (0.1, 0.1), (0.2, -0.25)])
def test_tilt_of_inverts_normal_from_pitch(pitch, roll):
    from hybrid_vo.road import tilt_of

    assert tilt_of(normal_from_pitch(pitch, roll)) == (pytest.approx(pitch, abs=1e-12), pytest.approx(roll, abs=1e-12))
