"""hybrid_vo.synth.preview: the contact sheet of one rendered frame."""
from __future__ import annotations

import numpy as np
import pytest


def test_contact_sheet_stacks_five_panels():
    pytest.importorskip("open3d")
    from hybrid_vo.synth.preview import render_contact_sheet

    sheet = render_contact_sheet(size=(160, 48), frame=20)
    assert sheet.shape == (5 * 48, 160, 3) and sheet.dtype == np.uint8
    left, right, depth = sheet[:48], sheet[48:96], sheet[96:144]
    assert not np.array_equal(left, right)          # two cameras, 0.54 m apart
    assert (depth.sum(axis=2) > 0).mean() > 0.5     # the road and the street are rendered
