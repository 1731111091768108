"""The L-VO learning curve (``hybrid-vo eval lvo-curve``): test error against the number of
training pairs (:func:`data_curve`), or against the optimiser steps of one run
(:func:`steps_curve`, every variant of the reports).

A run folder holds the summary.json of ``hybrid-vo train lvo`` (training pairs, steps,
validation errors); a report folder holds the report.json of ``hybrid-vo eval lvo`` on the test
split. Runs of several training lengths (the same pair counts trained on further) give one line
each. Errors: t_rel %, r_rel deg/100 m (the mean over the test sequences); validation RMSE in m
and deg.
"""
from __future__ import annotations

import json
from pathlib import Path

from hybrid_vo.errors import InputError
from hybrid_vo.io.atomic import write_figure_atomic, write_text_atomic


def _read_json(path: Path, hint: str):
    if not path.is_file():
        raise InputError(f"missing ({hint})", path)
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"not JSON: {exc}", path) from None


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save_figure(fig, path: Path) -> None:
    """``fig`` as a PNG at ``path`` (dpi 120), atomically."""
    write_figure_atomic(fig, path, dpi=120)


def _write_tables(out: Path, name: str, md: list[str], rows: list[dict]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / f"{name}.md", "\n".join(md) + "\n")
    write_text_atomic(out / f"{name}.json", json.dumps(rows, indent=2))


def default_reports(runs: list[Path]) -> list[Path]:
    """The report folder of each run folder: out/train_lvo_curve_N -> out/report_lvo_curve_N."""
    return [Path(str(r).replace("train_lvo_curve_", "report_lvo_curve_")) for r in runs]


def curve_row(run: Path, report: Path) -> dict:
    """One point of the learning curve: the run's training pairs, steps and validation errors,
    and its L-VO(3D) test errors (mean and per sequence t_rel)."""
    s = _read_json(run / "summary.json", "train the run first")
    r = _read_json(report / "report.json", f"hybrid-vo eval lvo --out {report} first")
    try:
        r3 = r["results"]["3d"]
        return {"run": str(run), "train_pairs": s["train_pairs"], "steps": s["steps"],
                "val_rmse_z": s["val"]["rmse_z"], "val_rmse_rot_deg": s["val"]["rmse_rot_deg"],
                "t_rel": r3["mean_of_sequences"]["t_rel"], "r_rel": r3["mean_of_sequences"]["r_rel"],
                "per_sequence": {k: v["t_rel"] for k, v in r3["per_sequence"].items()}}
    except (KeyError, TypeError) as exc:
        raise InputError(f"{run} / {report}: no {exc} (a summary.json of train lvo and a report.json "
                         "of eval lvo with an L-VO(3D) row)") from None


def data_curve(runs: list[Path], reports: list[Path] | None, out: Path) -> tuple[list[dict], str]:
    """Test t_rel / r_rel and validation RMSE of L-VO(3D) against the training pairs, one line
    per training length. reports: one folder per run (None: :func:`default_reports`). Writes
    OUT/curve.md, OUT/curve.json and OUT/curve.png; returns the rows and the markdown table."""
    if not runs:
        raise InputError("give the run folders (or --by-steps with --reports)")
    reports = default_reports(runs) if not reports else reports
    if len(reports) != len(runs):
        raise InputError(f"give one --reports folder per run folder ({len(reports)} for {len(runs)})")
    rows = sorted((curve_row(run, rep) for run, rep in zip(runs, reports)),
                  key=lambda x: (x["steps"], x["train_pairs"]))
    md = ["| training pairs | steps | val RMSE z (m) | val rot (deg) | test t_rel (%) | test r_rel (deg/100 m) |",
          "|---|---|---|---|---|---|"]
    md += [f"| {x['train_pairs']} | {x['steps']} | {x['val_rmse_z']:.3f} | {x['val_rmse_rot_deg']:.3f} | "
           f"{x['t_rel']:.2f} | {x['r_rel']:.2f} |" for x in rows]
    _write_tables(out, "curve", md, rows)
    _plot_data_curve(rows, out / "curve.png")
    return rows, "\n".join(md)


def _plot_data_curve(rows: list[dict], path: Path) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    budgets = sorted({x["steps"] for x in rows})   # one line per training length
    pairs = sorted({x["train_pairs"] for x in rows})
    panels = ((ax[0], "val_rmse_z", "validation RMSE z (m)"), (ax[1], "t_rel", "test t_rel (%)"),
              (ax[2], "r_rel", "test r_rel (deg/100 m)"))
    for axis, key, label in panels:
        for b in budgets:
            pts = [(x["train_pairs"], x[key]) for x in rows if x["steps"] == b]
            axis.plot(*zip(*pts), "o-", label=f"{b} steps")
        axis.set_xscale("log")
        axis.set_xticks(pairs)
        axis.set_xticklabels([f"{n / 1000:.3g}k" for n in pairs])
        axis.minorticks_off()
        axis.set_xlabel("training pairs")
        axis.set_ylabel(label)
        axis.grid(True, alpha=0.3)
        axis.legend()
    fig.suptitle("L-VO(3D) against training pairs (validation: held-out frames of the training worlds; "
                 "test: the synthetic test split)")
    fig.tight_layout()
    _save_figure(fig, path)
    plt.close(fig)


def _report_results(spec: str) -> dict:
    """{variant: results} of a report folder ``DIR`` or ``DIR=3d,...`` (only those variants;
    default 3d and 2d: the mean-motion row is left out)."""
    rep, _, only = spec.partition("=")
    r = _read_json(Path(rep) / "report.json", f"hybrid-vo eval lvo --out {rep} first")
    keep = set(only.split(",")) if only else {"3d", "2d"}
    if not isinstance(r, dict) or not isinstance(r.get("results"), dict):
        raise InputError("no 'results' (a report.json of hybrid-vo eval lvo)", Path(rep) / "report.json")
    return {v: x for v, x in r["results"].items() if v in keep}


def parse_steps(text: str) -> list[int]:
    """'10000,14000' -> [10000, 14000] (the --by-steps option)."""
    try:
        return [int(x) for x in text.split(",")]
    except ValueError:
        raise InputError(f"--by-steps must be comma-separated whole numbers, got {text!r}") from None


def steps_curve(steps: list[int], reports: list[str], out: Path) -> tuple[list[dict], str]:
    """Test t_rel / r_rel of each variant against the steps its checkpoint was trained for.
    reports: one folder per entry of ``steps`` (``DIR=3d`` keeps only those variants of it).
    Writes OUT/steps.md, OUT/steps.json and OUT/steps.png; returns the rows and the markdown."""
    if len(steps) != len(reports):
        raise InputError(f"give one --reports folder per entry of --by-steps ({len(reports)} for {len(steps)})")
    res = [(k, _report_results(str(rep))) for k, rep in zip(steps, reports)]
    variants = sorted({v for _, r in res for v in r})
    rows = [{"steps": k, **{f"{v}_{m}": r[v]["mean_of_sequences"][m] for v in variants if v in r
                            for m in ("t_rel", "r_rel")}} for k, r in sorted(res, key=lambda kr: kr[0])]
    md = ["| steps | " + " | ".join(f"L-VO({v.upper()}) t_rel / r_rel" for v in variants) + " |",
          "|---|" + "---|" * len(variants)]
    md += [f"| {x['steps']} | " + " | ".join(f"{x[v + '_t_rel']:.2f} / {x[v + '_r_rel']:.2f}" if v + "_t_rel" in x
                                             else "-" for v in variants) + " |" for x in rows]
    _write_tables(out, "steps", md, rows)
    _plot_steps_curve(rows, variants, out / "steps.png")
    return rows, "\n".join(md)


def _plot_steps_curve(rows: list[dict], variants: list[str], path: Path) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    for axis, key, label in ((ax[0], "t_rel", "t_rel (%)"), (ax[1], "r_rel", "r_rel (deg/100 m)")):
        for v in variants:
            pts = [(x["steps"], x[f"{v}_{key}"]) for x in rows if f"{v}_{key}" in x]
            axis.plot(*zip(*pts), "o-", label=f"L-VO({v.upper()})")
        axis.set_xlabel("optimiser steps (batch 16)")
        axis.set_ylabel(f"test {label}")
        axis.grid(True, alpha=0.3)
        axis.legend()
    fig.suptitle("L-VO on the synthetic test split against training length")
    fig.tight_layout()
    _save_figure(fig, path)
    plt.close(fig)

