"""The Typer applications the command modules register on (kept free of heavy imports)."""
from __future__ import annotations

import typer

app = typer.Typer(
    name="hybrid-vo",
    help="Learned monocular visual odometry (L-VO + PnP/RANSAC fused in GTSAM) with dense mapping.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # plain help text: rich markup would turn "A:B:" into an emoji and eat [brackets]
    rich_markup_mode=None,
)
train_app = typer.Typer(help="Train a network (depth, flow, lvo).", no_args_is_help=True,
                        rich_markup_mode=None)
app.add_typer(train_app, name="train")
