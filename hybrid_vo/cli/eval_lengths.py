"""``hybrid-vo eval lengths RUN_DIR``: how much of each method's t_rel is the length of its steps
and how much their direction. The work: :mod:`hybrid_vo.eval.length_heading`."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import eval_app


@eval_app.command("lengths")
def eval_lengths_command(
    run: Path = typer.Argument(..., metavar="RUN_DIR", help="a hybrid-vo eval synthetic --out or hybrid-vo compare --out folder"),
    methods: str = typer.Option("fused,pnp,lvo,road,baseline", "--methods", help="comma list of the methods to split"),
    json_out: Optional[Path] = typer.Option(None, "--json", help="also write the numbers to this JSON file"),
) -> None:
    """Per method and world: t_rel % / r_rel deg/100 m, the length ratio (estimated over true
    path length) and t_rel again with every step at its true length, with one scale a world and
    with the true rotations; the pitch drift (deg per 100 moving pairs) and r_rel without it;
    then each method's mean row."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.eval.compare import parse_methods
    from hybrid_vo.eval.length_heading import format_lengths, length_heading_report
    from hybrid_vo.io.atomic import write_json_atomic

    report = length_heading_report(run, parse_methods(methods))
    typer.echo(format_lengths(report))
    if json_out is not None:
        write_json_atomic(json_out, report)
        note(f"eval lengths: wrote {json_out}")
