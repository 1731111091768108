"""``hybrid-vo tune``: choose defaults on synthetic training worlds (``tune fusion``: the
fusion's variance multipliers, consistency check and road anchor). The work:
:mod:`hybrid_vo.eval.fusion_sweep`."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from hybrid_vo.cli.app import tune_app
from hybrid_vo.cli.common import PipelineConfigOption, PresetOption


@tune_app.command("fusion")
def tune_fusion_command(
    seqs: str = typer.Option("00,01,02,08,09,11,12,13", "--seqs", help="synthetic training worlds, comma separated"),
    frames: int = typer.Option(300, "--frames", help="frames per world (from frame 0)"),
    seed: Optional[int] = typer.Option(None, "--seed", help="world seed (default 50, hybrid_vo.datasets.splits."
                                       "TUNING_SEED: worlds no shipped network saw)"),
    preset: PresetOption = "default",
    config: PipelineConfigOption = None,
    trajectories: Optional[Path] = typer.Option(None, "--trajectories", help="folder of KITTI pose files: worlds "
                                                "laid along these real trajectories (SEQ.txt) instead of generated drives"),
    out: Path = typer.Option(Path("runs/sweep_fusion"), "--out", help="output folder (sweep.json, sweep.md, "
                             "stream caches NN/)"),
    pnp_rot: str = typer.Option("1", "--pnp-rot", help="PnP rotation variance multipliers, comma separated"),
    pnp_trans: str = typer.Option("1", "--pnp-trans", help="PnP translation variance multipliers"),
    skip_trans: str = typer.Option("100", "--skip-trans", help="skip factors' translation multipliers on top of PnP's"),
    lvo_rot: str = typer.Option("1,3,10", "--lvo-rot", help="L-VO rotation variance multipliers"),
    lvo_trans: str = typer.Option("3,10,30,100", "--lvo-trans", help="L-VO translation variance multipliers"),
    lvo_align: str = typer.Option("none,scale,scale_rotation", "--lvo-align", help="L-VO alignment modes "
                                  "(FusionConfig.lvo_align)"),
    road_trans: str = typer.Option("0", "--road-trans", help="road stream length-variance multipliers (0 = the config's)"),
    consistency_window: str = typer.Option("", "--consistency-window", help="windows of the covariance "
                                           "consistency check (0 = off; default: the config's)"),
    consistency_gate: str = typer.Option("", "--consistency-gate", help="its gates (default: the config's)"),
    road_anchor_window: str = typer.Option("", "--road-anchor-window", help="windows of the road anchor "
                                           "(0 = off; default: the config's)"),
    road_anchor_gate: str = typer.Option("", "--road-anchor-gate", help="its gates (default: the config's)"),
    allow_test_split: bool = typer.Option(False, "--allow-test-split", help="let the paper's test-split worlds "
                                          "(03-07, 10) into the sweep (for diagnosis only)"),
) -> None:
    """Run the streams once per world, fuse the cached per-pair results again at every point of
    the grids and print the best 15 (lowest mean t_rel % + r_rel deg/100 m over the worlds), each
    world's single streams and the best settings as YAML for --config. Writes OUT/sweep.json
    (every point) and OUT/sweep.md."""
    from hybrid_vo.cli.common import note
    from hybrid_vo.datasets.selection import parse_seqs
    from hybrid_vo.datasets.splits import TUNING_SEED
    from hybrid_vo.errors import InputError
    from hybrid_vo.eval.fusion_sweep import (parse_align_modes, parse_grid, run_fusion_sweep, single_streams_line,
                                             sweep_table)

    texts = {"pnp_rot": pnp_rot, "pnp_trans": pnp_trans, "skip_trans": skip_trans, "lvo_rot": lvo_rot,
             "lvo_trans": lvo_trans, "lvo_align": lvo_align, "road_trans": road_trans,
             "consistency_window": consistency_window, "consistency_gate": consistency_gate,
             "road_anchor_window": road_anchor_window, "road_anchor_gate": road_anchor_gate}
    try:
        worlds = parse_seqs(seqs)
    except InputError as exc:
        raise InputError(f"--seqs: {exc.problem}") from None
    grids = {k: parse_align_modes(v) if k == "lvo_align" else parse_grid(v, "--" + k.replace("_", "-"))
             for k, v in texts.items()}  # in the order of sweep.json's "grids"
    res, yaml = run_fusion_sweep(worlds, frames, str(config) if config else None, out, grids,
                                 seed=TUNING_SEED if seed is None else seed, trajectories=trajectories,
                                 preset=preset, allow_test_split=allow_test_split, log=note)
    typer.echo(f"{sweep_table(res)}\n{single_streams_line(res)}\n{yaml}")
    note(f"tune fusion: wrote {out / 'sweep.json'} and {out / 'sweep.md'}")
