"""``hybrid-vo bench pipeline`` (hybrid_vo.bench.pipeline): every stage timed, the wall time
per pair, frames/s per method, serial and beside the networks; bad options exit 2."""
from __future__ import annotations

import json

from cli_helpers import run


def test_a_short_run_reports_every_stage(tmp_path, monkeypatch, capsys):
    from hybrid_vo.odometry.results import STAGES

    monkeypatch.setenv("HYBRID_VO_CACHE", str(tmp_path / "cache"))
    code, out, err = run(["bench", "pipeline", "--frames", "0:8", "--preset", "fast", "--serial", "--json"], capsys)
    assert code == 0, err
    res = json.loads(out)
    assert res["pairs"] == 7 and res["parallel"] is False and set(res["stage_ms_median"]) == set(STAGES)
    assert res["stage_ms_median"]["lvo"] < 0.5 < res["stage_ms_median"]["pnp"]   # fast: no L-VO
    # serial: the wall time per pair is the stages one after another (plus little)
    assert res["end_to_end_ms_median"] >= 0.9 * res["stage_sum_ms_median"]
    assert set(res["fps_per_method"]) == {"pnp", "road", "fused"}
    code, out, _ = run(["bench", "pipeline", "--frames", "0:8", "--preset", "fast"], capsys)
    assert code == 0 and "frames/s end to end" in out and "PnP beside the networks" in out


def test_a_bad_override_exits_2(capsys):
    code, _, err = run(["bench", "pipeline", "--fusion", "online"], capsys)
    assert code == 2 and "fusion.mode" in err
