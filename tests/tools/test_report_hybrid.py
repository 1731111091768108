"""tools/report_hybrid.py's table: per-world checks, means and the NEES columns."""
from __future__ import annotations

import pytest

from tools.report_hybrid import format_report


def _summary(pnp, lvo, fused, nees_pnp, med_pnp):
    return {"path_length_m": 300.0, "methods": {
        "pnp": {"t_rel": pnp, "r_rel": 1.0, "nees": nees_pnp, "nees_median": med_pnp},
        "lvo": {"t_rel": lvo, "r_rel": 2.0, "nees": 6.0, "nees_median": 5.0},
        "fused": {"t_rel": fused, "r_rel": 0.5}}}


def test_report_checks_each_world_and_gives_mean_and_median_nees():
    rows = {"03": _summary(3.0, 9.0, 3.2, 1000.0, 4.0), "04": _summary(2.0, 8.0, 1.5, 8.0, 6.0)}
    text, agg = format_report(rows, ["pnp", "lvo", "fused"])
    assert agg["goals"]["fused_at_or_below_best_single_per_sequence"] == {"03": False, "04": True}
    assert agg["mean"]["fused"]["t_rel"] == pytest.approx(2.35)
    assert agg["goals"]["fused_mean_t_rel_below_2"] is False
    assert agg["mean_nees"]["pnp"] == pytest.approx(504.0)  # ruled by the gross failure
    assert agg["median_nees"]["pnp"] == pytest.approx(5.0)
    assert "1000.0 / 4.0" in text and "504.0 / 5.0" in text
