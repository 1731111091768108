#!/usr/bin/env python
"""The L-VO learning curve: test error against the number of training pairs.

    .venv/bin/python tools/lvo_curve_table.py out/train_lvo_curve_{2000,5000,10000,0} \
        [--reports out/report_lvo_curve_{2000,5000,10000,0}] [--out out/lvo_curve]

The training-length curve of one run (test error against optimiser steps, for every variant in
the reports):

    .venv/bin/python tools/lvo_curve_table.py --by-steps 10000,14000,24000,38000 \
        --reports out/report_lvo_scale_{10k,14k,24k,38k} --out out/lvo_steps

Runs of several training lengths (the same pair counts trained on further) give one line each.
(``DIR=3d`` takes only those variants of a report: one whose 2D model is of other steps.)

Each run folder holds the summary.json of ``hybrid-vo train lvo`` (training pairs, steps,
validation errors); its report is ``tools/report_lvo.py``'s report.json on the test split (by
default out/report_lvo_curve_<N> for run folder ..._<N>). Writes OUT/curve.md, OUT/curve.json
and OUT/curve.png (validation RMSE z, test t_rel and r_rel against training pairs, log x).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="*", type=Path)
    ap.add_argument("--reports", nargs="*", type=Path, default=None)
    ap.add_argument("--by-steps", default=None, help="comma-separated steps of --reports: the training-length curve")
    ap.add_argument("--out", type=Path, default=Path("out/lvo_curve"))
    a = ap.parse_args(argv)
    if a.by_steps:
        return steps_curve([int(x) for x in a.by_steps.split(",")], a.reports or [], a.out)
    if not a.runs:
        raise SystemExit("give the run folders (or --by-steps with --reports)")
    reports = a.reports or [Path(str(r).replace("train_lvo_curve_", "report_lvo_curve_")) for r in a.runs]
    if len(reports) != len(a.runs):
        raise SystemExit("give one report folder per run folder")
    rows = []
    for run, rep in zip(a.runs, reports):
        for f in (run / "summary.json", rep / "report.json"):
            if not f.is_file():
                raise SystemExit(f"{f}: missing (train the run / report it first)")
        s = json.loads((run / "summary.json").read_text())
        r = json.loads((rep / "report.json").read_text())["results"]["3d"]
        rows.append({"run": str(run), "train_pairs": s["train_pairs"], "steps": s["steps"],
                     "val_rmse_z": s["val"]["rmse_z"], "val_rmse_rot_deg": s["val"]["rmse_rot_deg"],
                     "t_rel": r["mean_of_sequences"]["t_rel"], "r_rel": r["mean_of_sequences"]["r_rel"],
                     "per_sequence": {k: v["t_rel"] for k, v in r["per_sequence"].items()}})
    rows.sort(key=lambda x: (x["steps"], x["train_pairs"]))
    a.out.mkdir(parents=True, exist_ok=True)
    md = ["| training pairs | steps | val RMSE z (m) | val rot (deg) | test t_rel (%) | test r_rel (deg/100 m) |",
          "|---|---|---|---|---|---|"]
    md += [f"| {x['train_pairs']} | {x['steps']} | {x['val_rmse_z']:.3f} | {x['val_rmse_rot_deg']:.3f} | "
           f"{x['t_rel']:.2f} | {x['r_rel']:.2f} |" for x in rows]
    (a.out / "curve.md").write_text("\n".join(md) + "\n")
    (a.out / "curve.json").write_text(json.dumps(rows, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig.suptitle("L-VO(3D) against training pairs (validation: held-out frames of the training worlds; test: the synthetic test split)")
    fig.tight_layout()
    fig.savefig(a.out / "curve.png", dpi=120)
    print("\n".join(md))


def steps_curve(steps: list[int], reports: list[Path], out: Path) -> None:
    """Test t_rel / r_rel of each variant against the steps its checkpoint was trained for."""
    if len(steps) != len(reports):
        raise SystemExit("give one --reports folder per entry of --by-steps")
    res = []
    for k, rep in zip(steps, reports):
        rep, _, only = str(rep).partition("=")  # DIR=3d: only these variants of that report
        f = Path(rep) / "report.json"
        if not f.is_file():
            raise SystemExit(f"{f}: missing (tools/report_lvo.py --out {rep} first)")
        keep = set(only.split(",")) if only else {"3d", "2d"}
        res.append((k, {v: r for v, r in json.loads(f.read_text())["results"].items() if v in keep}))
    variants = sorted({v for _, r in res for v in r})
    rows = [{"steps": k, **{f"{v}_{m}": r[v]["mean_of_sequences"][m] for v in variants if v in r
                            for m in ("t_rel", "r_rel")}} for k, r in sorted(res)]
    md = ["| steps | " + " | ".join(f"L-VO({v.upper()}) t_rel / r_rel" for v in variants) + " |",
          "|---|" + "---|" * len(variants)]
    md += [f"| {x['steps']} | " + " | ".join(f"{x[v + '_t_rel']:.2f} / {x[v + '_r_rel']:.2f}" if v + "_t_rel" in x
                                             else "-" for v in variants) + " |" for x in rows]
    out.mkdir(parents=True, exist_ok=True)
    (out / "steps.md").write_text("\n".join(md) + "\n")
    (out / "steps.json").write_text(json.dumps(rows, indent=2))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig.savefig(out / "steps.png", dpi=120)
    print("\n".join(md))


if __name__ == "__main__":
    main()
