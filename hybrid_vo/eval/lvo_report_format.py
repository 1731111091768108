"""The markdown of ``hybrid-vo eval lvo`` (:mod:`hybrid_vo.eval.lvo_report`): the Table-I style
error table, the paper's means, NEES, depth-scale elasticity, step lengths and timings."""
from __future__ import annotations

import numpy as np

PAPER = {  # Table I of the paper (real KITTI, 320x92): (t_rel %, r_rel deg/100 m)
    "2d": {"03": (3.35, 1.62), "04": (4.15, 2.53), "05": (2.49, 1.19), "06": (3.19, 1.54),
           "07": (17.2, 10.4), "10": (7.24, 3.06), "mean": (6.27, 3.39)},
    "3d": {"03": (3.18, 1.31), "04": (2.04, 0.81), "05": (2.59, 0.99), "06": (1.39, 0.95),
           "07": (2.81, 2.54), "10": (4.38, 3.12), "mean": (2.73, 1.62)},
}
FLOW_NAMES = {"dis": "DIS", "learned": "learned flow network"}


def _num(x) -> str:
    """A metric with two decimals, '-' where there is none (a run shorter than 100 m)."""
    return "-" if x is None else f"{x:.2f}"


def _name(v: str) -> str:
    return f"L-VO({v.upper()})" if v in ("3d", "2d") else v


def _header(opts, seed: int) -> str:
    """The line saying what the inputs were (``seed``: the test worlds' seed)."""
    pix, sc = opts.depth_noise
    return (f"Depth: {opts.depth}" + (f" + noise (log-std pixel {pix}, scale {sc})" if opts.depth == "gt" else "")
            + f"; flow: {FLOW_NAMES.get(opts.flow, 'exact (synthetic ground truth)')}"
            + (f" + {opts.flow_noise} px noise" if opts.flow_noise > 0 else "")
            + f"; translation mean: {opts.mean}; {opts.frames} frames max per sequence "
            f"(from frame 0 of the KITTI trajectory), world seed {seed}.")


def _error_table(gts: dict, results: dict) -> list[str]:
    """t_rel / r_rel per sequence and their mean, one column pair per row of ``results``."""
    variants = list(results)
    head = "| Seq. | frames | length (m) | " + " | ".join(
        f"{_name(v)} t_rel (%) | {_name(v)} r_rel (deg/100 m)" for v in variants) + " |"
    lines = [head, "|" + "---|" * (3 + 2 * len(variants))]
    for s, gt in gts.items():
        length = float(np.sum(np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)))
        cells = []
        for v in variants:
            e = results[v].per_sequence[s]
            cells += [_num(e.t_rel), _num(e.r_rel)]
        lines.append(f"| {s} | {len(gt)} | {length:.0f} | " + " | ".join(cells) + " |")
    cells = []
    for v in variants:
        cells += [_num(results[v].t_rel_mean), _num(results[v].r_rel_mean)]
    lines.append("| Mean | | | " + " | ".join(cells) + " |")
    return lines


def _paper_table(variants: list[str]) -> list[str]:
    return ["| reference | t_rel | r_rel |", "|---|---|---|",
            *[f"| paper L-VO({v.upper()}) (real KITTI) mean | {PAPER[v]['mean'][0]:.2f} % | "
              f"{PAPER[v]['mean'][1]:.2f} deg/100 m |" for v in variants if v in PAPER]]


def _nees_tables(seqs: list[str], reports: dict) -> list[str]:
    nets = list(reports)
    return ["| model | mean NEES (6 dof, ideal 6) | median NEES | mean filled fraction |", "|---|---|---|---|",
            *[f"| L-VO({v.upper()}) | {r.nees['nees6_mean']:.2f} | {r.nees['nees6_median']:.2f} | "
              f"{r.nees['fill_fraction_mean']:.3f} |" for v, r in reports.items()], "",
            "NEES per sequence, mean / median (6 dof, calibrated: 6 / 5.35):", "",
            "| Seq. | " + " | ".join(f"L-VO({v.upper()})" for v in nets) + " |", "|---|" + "---|" * len(nets),
            *[f"| {sq} | " + " | ".join(f"{reports[v].nees['per_sequence'][sq]['mean']:.2f} / "
                                        f"{reports[v].nees['per_sequence'][sq]['median']:.2f}" for v in nets) + " |"
              for sq in seqs], ""]


def _elasticity_table(seqs: list[str], reports: dict) -> list[str]:
    el = [v for v, r in reports.items() if r.elasticity is not None]
    if not el:
        return []
    return ["Depth-scale elasticity of the step length (1: follows the depth's scale, 0: ignores it):", "",
            "| Seq. | " + " | ".join(f"L-VO({v.upper()})" for v in el) + " |", "|---|" + "---|" * len(el),
            *[f"| {sq} | " + " | ".join(f"{reports[v].elasticity[sq]:.2f}" for v in el) + " |" for sq in seqs], ""]


def _length_table(seqs: list[str], reports: dict) -> list[str]:
    lv = list(reports)
    if not lv:
        return []
    cell = lambda d: f"{d['length_ratio']:.3f} | {_num(d['t_rel_true_lengths'])}"
    return ["Step length: path-length ratio (estimated / true) and t_rel (%) with every step at its "
            "true length (direction and rotation kept; hybrid-vo eval lengths):", "",
            "| Seq. | " + " | ".join(f"{_name(v)} length ratio | {_name(v)} t_rel, true lengths" for v in lv) + " |",
            "|---|" + "---|---|" * len(lv),
            *[f"| {sq} | " + " | ".join(cell(reports[v].lengths[sq]) for v in lv) + " |" for sq in seqs], ""]


def _timing_table(reports: dict) -> list[str]:
    return ["| model | DIS flow (ms/pair) | association + network, closed mean (ms/pair) | "
            "with 10000-sample mean (ms/pair) |", "|---|---|---|---|",
            *[f"| L-VO({v.upper()}) | {r.timing['dis_flow_s'] * 1e3:.1f} | {r.timing['lvo_closed_s'] * 1e3:.1f} | "
              f"{r.timing['lvo_sample10000_s'] * 1e3:.1f} |" for v, r in reports.items()], ""]


def format_lvo_report(opts, gts: dict, results: dict, reports: dict, seed: int) -> str:
    """The report's markdown. opts: LVOReportOptions; gts: {seq: ground-truth poses (N, 4, 4)};
    results: {row name: SequenceSetErrors} (the models, then the mean-motion reference);
    reports: {variant: VariantReport} of the models; seed: the test worlds' seed."""
    seqs = list(gts)
    md = ["# L-VO on the synthetic test sequences (Table-I style)", "", _header(opts, seed), "",
          *_error_table(gts, results), "", *_paper_table(list(results)), "",
          *_nees_tables(seqs, reports), *_elasticity_table(seqs, reports), *_length_table(seqs, reports),
          *_timing_table(reports)]
    return "\n".join(md)
