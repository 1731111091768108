"""hybrid_vo.bench.frontend (``hybrid-vo bench frontend``): the rounds alternate every
function, the medians are over the rounds, and the command times every network and backend."""
from __future__ import annotations

import json

import pytest

from cli_helpers import run
from hybrid_vo.bench.frontend import time_alternating, time_call


def test_time_call_counts_warmup_and_repeats():
    calls = []
    r = time_call(lambda: calls.append(1), repeats=5, warmup=2)
    assert len(calls) == 7
    assert 0 <= r["median_ms"] <= r["p90_ms"] and r["fps_at_median"] > 0


def test_rounds_alternate_every_function():
    order = []
    res = time_alternating({"a": lambda: order.append("a"), "b": lambda: order.append("b")}, repeats=4, rounds=2)
    # round 1: a (3 warm-up + 2 timed), then b; round 2 the same
    assert order == ["a"] * 5 + ["b"] * 5 + ["a"] * 5 + ["b"] * 5
    assert set(res) == {"a", "b"} and len(res["a"]["round_medians_ms"]) == 2


def test_bench_frontend_times_every_network_and_backend(capsys, tmp_path):
    out = tmp_path / "fe.json"
    code, stdout, _ = run(["bench", "frontend", "--repeats", "2", "--rounds", "1", "--json",
                           "--json-out", str(out)], capsys)
    assert code == 0
    res = json.loads(stdout)
    assert res == json.loads(out.read_text()) and res["size"] == [320, 96]
    b = res["backends"]
    for name in ("depth_shipped_torch", "lvo_3d_torch", "flow_dis_ultrafast", "flow_dis_fast", "flow_dis_medium"):
        assert b[name]["median_ms"] > 0, name
    assert b["depth_shipped_torch"]["params_M"] > 1.0


@pytest.mark.parametrize("args, message", [(["--repeats", "0"], "at least 1"), (["--size", "99"], "99")])
def test_bench_frontend_refuses_bad_options(args, message, capsys):
    code, _, err = run(["bench", "frontend", *args], capsys)
    assert code == 2 and message in err
