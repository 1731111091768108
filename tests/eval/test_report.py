"""hybrid_vo.eval.report: the summary.json aggregator behind ``hybrid-vo report``."""
from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from hybrid_vo.errors import InputError
from hybrid_vo.eval.report import (aggregate, find_summaries, format_csv, format_markdown, load_summary,
                                   plot_report, report_from_paths, run_labels)


def _summary(seq, pnp, lvo, fused, nees_pnp, med_pnp):
    return {"sequence": seq, "frames": [0, 299], "source": "synthetic", "path_length_m": 300.0, "methods": {
        "pnp": {"t_rel": pnp, "r_rel": 1.0, "ate": 2.0, "fps": 20.0, "nees": nees_pnp, "nees_median": med_pnp},
        "lvo": {"t_rel": lvo, "r_rel": 2.0, "ate": 4.0, "fps": 30.0, "nees": 6.0, "nees_median": 5.0},
        "fused": {"t_rel": fused, "r_rel": 0.5, "ate": 1.0, "fps": 18.0,
                  "drift": {"drift_t_pct": 1.5}, "per_frame": {"scale_err_pct": 3.0}},
        "stereo": {"skipped": "no right camera"}}}


def _write(tmp_path, name, summ):
    d = tmp_path / name
    d.mkdir(parents=True)
    (d / "summary.json").write_text(json.dumps(summ))
    (d / "_state").mkdir()
    (d / "_state" / "summary.json").write_text("{}")  # a compare run's state is not a run
    return d


def test_each_world_checked_means_and_median_of_medians():
    rows = [_summary("03", 3.0, 9.0, 3.2, 1000.0, 4.0), _summary("04", 2.0, 8.0, 1.5, 8.0, 6.0)]
    agg = aggregate(rows, ["03", "04"], metrics=["t_rel", "r_rel", "nees", "nees_median"])
    assert agg["fused_at_or_below_best_single"] == {"03": False, "04": True}
    assert agg["mean"]["fused"]["t_rel"] == pytest.approx(2.35)
    assert agg["mean"]["pnp"]["nees"] == pytest.approx(504.0)  # ruled by the gross failure
    assert agg["mean"]["pnp"]["nees_median"] == pytest.approx(5.0)
    assert agg["mean"]["stereo"]["t_rel"] is None and agg["runs_with_value"]["stereo"]["t_rel"] == 0
    assert agg["methods"] == ["pnp", "lvo", "fused", "stereo"]  # compare's order
    assert aggregate([{"sequence": "1", "methods": {"x": {}, "fused": {}, "baseline": {}}}], ["r"])["methods"] \
        == ["baseline", "fused", "x"]
    text = format_markdown(agg)
    assert "| 03 | 03 | 300 | 3.00 | 9.00 | 3.20 | - |" in text
    assert "**2.35**" in text  # fused has the best mean t_rel
    assert "fused t_rel <= best single stream: 03 no, 04 yes" in text


def test_nested_metrics_and_csv_round_trip():
    agg = aggregate([_summary("05", 2.0, 8.0, 1.5, 8.0, 6.0)], ["a"], methods=["fused", "pnp"],
                    metrics=["drift_t_pct", "scale_err_pct", "fps"])
    assert agg["rows"][0]["values"]["fused"] == {"drift_t_pct": 1.5, "scale_err_pct": 3.0, "fps": 18.0}
    assert agg["rows"][0]["values"]["pnp"]["drift_t_pct"] is None
    rows = list(csv.DictReader(io.StringIO(format_csv(agg))))
    assert [(r["run"], r["method"]) for r in rows] == [("a", "fused"), ("a", "pnp"), ("mean", "fused"), ("mean", "pnp")]
    assert float(rows[0]["drift_t_pct"]) == 1.5 and rows[1]["drift_t_pct"] == ""
    mean_line = format_markdown(agg).splitlines()[3]
    assert mean_line.startswith("| mean") and mean_line.endswith("| 18.00 | **20.00** |")  # fps: higher is better


def test_folders_are_searched_and_runs_named_by_their_folder(tmp_path):
    _write(tmp_path, "cfgA/05", _summary("05", 2.0, 8.0, 1.5, 8.0, 6.0))
    _write(tmp_path, "cfgB/05", _summary("05", 2.5, 8.0, 1.0, 8.0, 6.0))
    files = find_summaries([tmp_path])
    assert [f.parent.parent.name for f in files] == ["cfgA", "cfgB"]
    assert run_labels(files) == ["cfgA/05", "cfgB/05"]
    agg = report_from_paths([tmp_path / "cfgB", tmp_path / "cfgA" / "05" / "summary.json"], metrics=["t_rel"])
    assert [r["run"] for r in agg["rows"]] == ["cfgB/05", "cfgA/05"]
    assert agg["mean"]["fused"]["t_rel"] == pytest.approx(1.25)


@pytest.mark.parametrize("text, key", [("{", "not a JSON file"), ("[]", "JSON object"),
                                       ('{"sequence": "05"}', "'methods'"),
                                       ('{"sequence": "05", "methods": {"pnp": 3}}', "'methods'"),
                                       ('{"sequence": "05", "methods": {"pnp": {"t_rel": "x"}}}', "methods.pnp.t_rel")])
def test_bad_summary_names_file_and_key(tmp_path, text, key):
    p = tmp_path / "summary.json"
    p.write_text(text)
    with pytest.raises(InputError) as ei:
        load_summary(p)
    assert str(p) in str(ei.value) and key in str(ei.value)


def test_missing_paths_and_unknown_methods(tmp_path):
    with pytest.raises(InputError, match="no summary.json"):
        find_summaries([tmp_path])
    with pytest.raises(InputError, match="no such file"):
        find_summaries([tmp_path / "nope"])
    _write(tmp_path, "r", _summary("05", 2.0, 8.0, 1.5, 8.0, 6.0))
    with pytest.raises(InputError, match="road"):
        report_from_paths([tmp_path], methods=["road"])


def test_bar_plot_draws_each_method_colour(tmp_path):
    import matplotlib.colors as mcolors
    import matplotlib.image as mimage

    agg = aggregate([_summary("03", 3.0, 9.0, 3.2, 1, 1), _summary("04", 2.0, 8.0, 1.5, 1, 1)], ["03", "04"],
                    methods=["pnp", "lvo"], metrics=["t_rel"])
    img = mimage.imread(plot_report(agg, tmp_path / "r.png"))[..., :3]

    def pixels(colour):
        return int(np.sum(np.all(np.abs(img - np.asarray(mcolors.to_rgb(colour))) < 0.02, axis=2)))

    assert pixels("tab:blue") > 200 and pixels("tab:red") > 200  # pnp, lvo bars
    assert pixels("tab:green") == 0  # no third method
