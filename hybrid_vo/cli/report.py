"""``hybrid-vo report``: one table of many compare runs (their summary.json files), like
evo_res (the work: :mod:`hybrid_vo.eval.report`)."""
from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from hybrid_vo.cli.app import app


@app.command()
def report(
    paths: List[Path] = typer.Argument(..., help="summary.json files, or folders searched for them"),
    methods: Optional[str] = typer.Option(None, "--methods", help="comma list of methods to show (default: every method found)"),
    metrics: str = typer.Option("t_rel,r_rel,ate,fps", "--metrics", help="comma list of t_rel, r_rel, ate, fps, "
                                "nees, nees_median, drift_t_pct, drift_r_deg, trans_err_m, scale_err_pct, rot_err_deg"),
    out: Optional[Path] = typer.Option(None, "--out", help="write OUT/report.md, report.csv, report.json and report.png"),
    as_csv: bool = typer.Option(False, "--csv", help="print CSV instead of the markdown table"),
) -> None:
    """Aggregate the summary.json files of hybrid-vo compare runs: a row per run, a column per
    method and metric, the mean row (markdown, or CSV with --csv); with --out also a PNG bar plot."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.eval.report import format_csv, format_markdown, parse_metrics, report_from_paths, write_report

    ms = None
    if methods is not None:
        ms = list(dict.fromkeys(m.strip() for m in methods.split(",") if m.strip())) or None
    agg = report_from_paths(paths, methods=ms, metrics=parse_metrics(metrics))
    typer.echo(format_csv(agg).rstrip("\n") if as_csv else format_markdown(agg))
    if out is not None:
        files = write_report(agg, out)
        note(f"report: {len(agg['rows'])} runs; wrote " + ", ".join(str(p) for p in files.values()))
