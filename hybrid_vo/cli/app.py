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
# command groups whose commands live in several modules of this package
eval_app = typer.Typer(invoke_without_command=True, rich_markup_mode=None, no_args_is_help=False)
app.add_typer(eval_app, name="eval")
bench_app = typer.Typer(help="Timings of the product.", no_args_is_help=True, rich_markup_mode=None)
app.add_typer(bench_app, name="bench")
tune_app = typer.Typer(help="Choose defaults on training data (never on what is scored).", no_args_is_help=True,
                       rich_markup_mode=None)
app.add_typer(tune_app, name="tune")
