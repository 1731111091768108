"""Results of many runs in one table (``hybrid-vo report``, like evo_res): the summary.json
files that ``hybrid-vo compare`` writes (docs/conventions.md), one row per run, one column
per method and metric, a mean row, as markdown, CSV and a PNG bar plot.

A run's summary is ``{"sequence", "frames", "source", "methods": {m: {"t_rel", "r_rel",
"segments", "ate", "fps", "nees", "nees_median", "drift": {...}, "per_frame": {...}}}}``;
a method that was skipped (``{"skipped": why}``) or has no value gives an empty cell.
The mean row is the mean over the runs that have the value (``nees_median``: the median of
the medians); "fused <= best single" checks, per run, that the fused t_rel is at most the
best of the pnp / lvo / road streams'.
"""
from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path

import numpy as np

from hybrid_vo.errors import InputError
from hybrid_vo.streams import ALL_STREAMS as SINGLE_STREAMS
from hybrid_vo.io.atomic import write_figure_atomic

# metric -> (path into a method's entry, column label); lower is better for all but fps
METRICS = {
    "t_rel": (("t_rel",), "t_rel %"), "r_rel": (("r_rel",), "r_rel deg/100m"),
    "ate": (("ate",), "ATE m"), "fps": (("fps",), "frames/s"),
    "nees": (("nees",), "NEES mean"), "nees_median": (("nees_median",), "NEES median"),
    "drift_t_pct": (("drift", "drift_t_pct"), "drift %"), "drift_r_deg": (("drift", "drift_r_deg"), "drift deg"),
    "trans_err_m": (("per_frame", "trans_err_m"), "t_err m/frame"),
    "scale_err_pct": (("per_frame", "scale_err_pct"), "scale err %"),
    "rot_err_deg": (("per_frame", "rot_err_deg"), "r_err deg/frame"),
}
DEFAULT_METRICS = ("t_rel", "r_rel", "ate", "fps")
COLOURS = ["tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink",
           "tab:olive", "tab:cyan"]


def parse_metrics(text: str | None) -> list[str]:
    """'t_rel, ate' -> ['t_rel', 'ate'] (known metrics, once each, in order)."""
    ms = list(dict.fromkeys(m.strip() for m in (text or "").split(",") if m.strip()))
    bad = [m for m in ms if m not in METRICS]
    if bad or not ms:
        raise InputError(f"--metrics: unknown metric(s) {bad or [text]}; choose from {', '.join(METRICS)}")
    return ms


def find_summaries(paths) -> list[Path]:
    """The summary.json files named by ``paths``: files, or folders searched recursively
    (a compare run's _state/ folders left out). Sorted, each once."""
    found: list[Path] = []
    for p in map(Path, paths):
        if p.is_file():
            found.append(p)
        elif p.is_dir():
            hits = sorted(q for q in p.rglob("summary.json") if "_state" not in q.relative_to(p).parts)
            if not hits:
                raise InputError("no summary.json in this folder (write one with hybrid-vo compare)", p)
            found += hits
        else:
            raise InputError("no such file or folder", p)
    return list(dict.fromkeys(q.resolve() for q in found))


def load_summary(path: Path) -> dict:
    """A compare summary.json, checked: a JSON object with "sequence" and a "methods" object
    of objects. Bad files raise InputError naming the file and the key."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"cannot read ({exc.strerror})", path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not a JSON file ({exc})", path) from None
    if not isinstance(d, dict):
        raise InputError("a summary must be a JSON object", path)
    for key in ("sequence", "methods"):
        if key not in d:
            raise InputError(f"key {key!r} is missing (not a hybrid-vo compare summary)", path)
    if not isinstance(d["methods"], dict) or not all(isinstance(v, dict) for v in d["methods"].values()):
        raise InputError("key 'methods' must map each method to an object", path)
    for m, r in d["methods"].items():
        for k, v in r.items():
            if k in ("t_rel", "r_rel", "ate", "fps", "nees", "nees_median") and v is not None \
                    and not isinstance(v, (int, float)):
                raise InputError(f"key 'methods.{m}.{k}' must be a number or null, got {v!r}", path)
    return d


def run_labels(files: list[Path]) -> list[str]:
    """A short name per summary: its folder relative to the folders' common parent (the
    folder's own name when there is one summary)."""
    dirs = [Path(f).resolve().parent for f in files]
    if len(dirs) == 1:
        return [dirs[0].name or str(dirs[0])]
    base = Path(os.path.commonpath([str(d) for d in dirs]))
    labels = [str(d.relative_to(base)) if d != base else d.name for d in dirs]
    return [lab if lab not in ("", ".") else d.name for lab, d in zip(labels, dirs)]


def _value(entry: dict | None, metric: str):
    v = entry or {}
    for k in METRICS[metric][0]:
        v = v.get(k) if isinstance(v, dict) else None
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) else None


def aggregate(summaries: list[dict], labels: list[str], methods=None, metrics=DEFAULT_METRICS) -> dict:
    """The table of ``summaries`` (one per run, named by ``labels``):
    {"metrics", "methods", "rows": [{"run", "sequence", "path_length_m", "values": {m: {metric: v}}}],
    "mean": {m: {metric: v}}, "runs_with_value": {m: {metric: n}}, "fused_at_or_below_best_single": {run: bool}}."""
    if len(summaries) != len(labels):
        raise ValueError("one label per summary")
    metrics = list(metrics)
    if methods is None:  # compare's order (baseline, pnp, lvo, road, fused, stereo), then others
        from hybrid_vo.eval.compare import METHODS as ORDER

        found = list(dict.fromkeys(m for s in summaries for m in s["methods"]))
        methods = sorted(found, key=lambda m: (ORDER.index(m) if m in ORDER else len(ORDER), found.index(m)))
    methods = list(methods)
    rows, checks = [], {}
    for s, lab in zip(summaries, labels):
        M = s["methods"]
        vals = {m: {k: _value(M.get(m), k) for k in metrics} for m in methods}
        rows.append({"run": lab, "sequence": str(s["sequence"]), "path_length_m": s.get("path_length_m"),
                     "values": vals})
        fused = _value(M.get("fused"), "t_rel")
        singles = [v for v in (_value(M.get(m), "t_rel") for m in SINGLE_STREAMS) if v is not None]
        if fused is not None and singles:
            checks[lab] = bool(fused <= min(singles) + 1e-9)
    mean, count = {}, {}
    for m in methods:
        mean[m], count[m] = {}, {}
        for k in metrics:
            v = [r["values"][m][k] for r in rows if r["values"][m][k] is not None]
            count[m][k] = len(v)
            mean[m][k] = (float(np.median(v)) if k == "nees_median" else float(np.mean(v))) if v else None
    return {"metrics": metrics, "methods": methods, "rows": rows, "mean": mean, "runs_with_value": count,
            "fused_at_or_below_best_single": checks}


def report_from_paths(paths, methods=None, metrics=DEFAULT_METRICS) -> dict:
    """find_summaries + load_summary + aggregate; the files are listed under "files"."""
    files = find_summaries(paths)
    summaries = [load_summary(f) for f in files]
    if methods is not None:
        known = {m for s in summaries for m in s["methods"]}
        missing = [m for m in methods if m not in known]
        if missing:
            raise InputError(f"--methods: no summary has method(s) {missing}; they have {sorted(known)}")
    agg = aggregate(summaries, run_labels(files), methods, metrics)
    agg["files"] = [str(f) for f in files]
    return agg


def _cells(agg: dict) -> tuple[list[str], list[list[str]]]:
    f = lambda v, p=2: "" if v is None else f"{v:.{p}f}"  # noqa: E731
    head = ["run", "seq", "m"] + [f"{m} {METRICS[k][1]}" for k in agg["metrics"] for m in agg["methods"]]
    body = []
    for r in agg["rows"]:
        body.append([r["run"], r["sequence"], f(r["path_length_m"], 0)]
                    + [f(r["values"][m][k]) for k in agg["metrics"] for m in agg["methods"]])
    body.append(["mean", "", ""] + [f(agg["mean"][m][k]) for k in agg["metrics"] for m in agg["methods"]])
    return head, body


def format_markdown(agg: dict) -> str:
    """A markdown table: one row per run, a column per metric and method, the mean row in
    bold where it is the best method of its metric, and the per-run fused check."""
    head, body = _cells(agg)
    for j, k in enumerate(agg["metrics"]):  # bold the best mean of each metric
        vals = {m: agg["mean"][m][k] for m in agg["methods"] if agg["mean"][m][k] is not None}
        if len(vals) > 1 and k != "nees" and k != "nees_median":
            best = (max if k == "fps" else min)(vals, key=vals.get)
            col = 3 + j * len(agg["methods"]) + agg["methods"].index(best)
            body[-1][col] = f"**{body[-1][col]}**"
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(c or "-" for c in row) + " |" for row in body]
    text = "\n".join(lines)
    text += ("\n\nm: path length of the ground truth; t_rel in %, r_rel in deg/100 m (KITTI devkit); "
             "mean: over the runs with a value (NEES median: median of the medians)")
    if agg["fused_at_or_below_best_single"]:
        text += "\nfused t_rel <= best single stream: " + ", ".join(
            f"{k} {'yes' if v else 'no'}" for k, v in agg["fused_at_or_below_best_single"].items())
    return text


def format_csv(agg: dict) -> str:
    """Tidy CSV: one line per run and method (run, sequence, path_length_m, method, metrics...),
    then the mean lines (run "mean")."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["run", "sequence", "path_length_m", "method", *agg["metrics"]])
    num = lambda v: "" if v is None else repr(float(v))  # noqa: E731
    for r in agg["rows"]:
        for m in agg["methods"]:
            w.writerow([r["run"], r["sequence"], num(r["path_length_m"]), m,
                        *[num(r["values"][m][k]) for k in agg["metrics"]]])
    for m in agg["methods"]:
        w.writerow(["mean", "", "", m, *[num(agg["mean"][m][k]) for k in agg["metrics"]]])
    return buf.getvalue()


def plot_report(agg: dict, path: Path) -> Path:
    """Grouped bars: one panel per metric, a group per run (and the mean), a bar per method
    (colours in method order: tab:blue, tab:red, ...). Written atomically; returns the path."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    path = Path(path)
    groups = [r["run"] for r in agg["rows"]] + ["mean"]
    n_m = len(agg["methods"])
    fig, axes = plt.subplots(len(agg["metrics"]), 1, figsize=(max(5.0, 0.9 * len(groups) * max(1, n_m) / 2 + 2),
                                                              2.6 * len(agg["metrics"])), squeeze=False)
    x = np.arange(len(groups))
    width = 0.8 / max(1, n_m)
    try:
        for ax, k in zip(axes[:, 0], agg["metrics"]):
            for j, m in enumerate(agg["methods"]):
                v = [r["values"][m][k] for r in agg["rows"]] + [agg["mean"][m][k]]
                ax.bar(x + (j - (n_m - 1) / 2) * width, [np.nan if a is None else a for a in v], width,
                       color=COLOURS[j % len(COLOURS)], label=m)
            if not any(agg["runs_with_value"][m][k] for m in agg["methods"]):
                ax.text(0.5, 0.5, "no values" + (" (runs shorter than 100 m)" if k in ("t_rel", "r_rel") else ""),
                        transform=ax.transAxes, ha="center", va="center", color="grey")
                ax.set_yticks([])
            ax.set_xlim(-0.5, len(groups) - 0.5)
            ax.set_ylabel(METRICS[k][1])
            ax.set_xticks(x)
            ax.set_xticklabels(groups, rotation=30 if len(groups) > 6 else 0, fontsize=8)
            ax.grid(axis="y", alpha=0.3)
        axes[0, 0].legend(fontsize=8, ncol=min(n_m, 6))
        fig.tight_layout()
        write_figure_atomic(fig, path, dpi=100)
    finally:
        plt.close(fig)
    return path


def write_report(agg: dict, out: Path) -> dict[str, Path]:
    """OUT/report.md, report.csv, report.json and report.png; returns them by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {"md": out / "report.md", "csv": out / "report.csv", "json": out / "report.json",
             "png": out / "report.png"}
    files["md"].write_text(format_markdown(agg) + "\n")
    files["csv"].write_text(format_csv(agg))
    files["json"].write_text(json.dumps(agg, indent=2))
    plot_report(agg, files["png"])
    return files
