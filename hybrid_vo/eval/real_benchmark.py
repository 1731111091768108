"""Out-of-sample benchmark on real KITTI clips (``hybrid-vo eval real``).

Every clip of the development data is scored with monocular methods that read the left camera
only, against a reference:
- the odometry clips with poses (01 frames 0-50 grey camera 0; 02, 08, 09 colour camera 2)
  against the recorded ground truth; 00 is left out (its images do not match its poses);
- the raw drive 2011_09_26_drive_0001 (108 urban grey frames, no recorded poses) against a
  stereo pseudo ground truth from both cameras at full resolution
  (:mod:`hybrid_vo.eval.stereo_reference`), whose own accuracy the benchmark measures on the
  clips that have ground truth and states beside the table.

Out of sample: for each clip, the depth weights used are the first of ``weights`` whose
training recipe (stored in the checkpoint) never read that clip, neither for training nor
for validation. A clip that every given weights saw is still run but marked in-sample and
left out of the pooled figure. Train such fold weights with ``hybrid-vo train depth`` and
the shipped recipe without the clips (docs/decisions.md names the folds).
"""
from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_vo.datasets.entries import parse_entry
from hybrid_vo.datasets.kitti import KittiOdometry
from hybrid_vo.datasets.kitti_raw import KittiRaw
from hybrid_vo.errors import InputError
from hybrid_vo.eval.compare import run_compare
from hybrid_vo.eval.trajectory_metrics import scale_errors
from hybrid_vo.io.poses import read_kitti_poses, write_kitti_poses

log = logging.getLogger(__name__)

RAW_DRIVE = "2011_09_26_drive_0001_sync"
REFERENCES = ("stereo_pnp", "stereo_ba")
METHODS = ("baseline", "pnp", "lvo", "road", "fused", "stereo")


@dataclass(frozen=True)
class Clip:
    """One scored clip: ``name`` as the tables say it, the source's sequence id, the camera
    the monocular methods read and the frames (None = all present)."""

    name: str
    seq: str
    camera: int
    frames: tuple[int, int] | None
    raw: bool = False


CLIPS = (Clip("raw 0001", RAW_DRIVE, 0, None, raw=True), Clip("01", "01", 0, (0, 51)),
         Clip("02", "02", 2, None), Clip("08", "08", 2, None), Clip("09", "09", 2, None))


def select_clips(names: str | None, clips=CLIPS) -> tuple[Clip, ...]:
    """The clips named in a comma list (a table name such as ``raw 0001`` or a sequence id such
    as ``01``); None or empty: all of them."""
    if not names or not names.strip():
        return tuple(clips)
    by = {c.name: c for c in clips} | {c.seq: c for c in clips}
    out = []
    for n in (x.strip() for x in names.split(",") if x.strip()):
        if n not in by:
            raise InputError(f"--clips: unknown clip {n!r} (choose from {', '.join(c.name for c in clips)})")
        if by[n] not in out:
            out.append(by[n])
    return tuple(out)


def training_clips(weights: str | Path) -> set[str]:
    """Sequence ids and raw drive names that a depth checkpoint's recipe read (training or
    validation); empty for weights without a stored recipe (treated as having seen nothing,
    so name such weights only when you know that)."""
    import torch

    ck = torch.load(str(weights), map_location="cpu", weights_only=False)
    data = ((ck.get("config") or {}).get("data") or {}) if isinstance(ck, dict) else {}
    seen = {parse_entry(e)[0] for key in ("stereo", "mono", "val") for e in data.get(key) or []}
    for drive in data.get("raw_drives") or []:
        seen.add(Path(str(drive)).name)
    return seen


def pick_weights(clip: Clip, weights: list[str], seen: dict[str, set[str]]) -> tuple[str, bool]:
    """(weights, out_of_sample): the first weights that never read ``clip``, else the first."""
    for w in weights:
        if clip.seq not in seen[w]:
            return w, True
    return weights[0], False


class WithPoses:
    """A sequence seen through other ground-truth poses (a reference), all else delegated."""

    def __init__(self, seq, poses: np.ndarray):
        if len(poses) != len(seq):
            raise InputError(f"{seq.name}: {len(poses)} reference poses for {len(seq)} frames (a cached "
                             "reference of other frames? delete OUT/reference/)")
        self._seq, self._poses = seq, np.asarray(poses, float)

    def __getattr__(self, name):
        return getattr(self._seq, name)

    def __len__(self) -> int:
        return len(self._seq)

    @property
    def poses(self) -> np.ndarray:
        return self._poses


def open_clip(clip: Clip, data_root: Path, size=(320, 96)):
    """The clip at ``size`` (None: full resolution)."""
    if clip.raw:
        return KittiRaw(data_root / "kitti_raw" / clip.seq[:10], clip.seq, camera=clip.camera,
                        frames=clip.frames, size=size)
    return KittiOdometry(data_root / "kitti", clip.seq, camera=clip.camera, frames=clip.frames,
                         size=size, source="kitti")


def reference_poses(clip: Clip, data_root: Path, method: str, cache: Path) -> np.ndarray:
    """Stereo reference poses (N, 4, 4) of the clip (world = its first frame), cached in
    ``cache`` (KITTI pose format) so a rerun reuses them."""
    path = cache / f"{clip.seq}_{method}.txt"
    if path.is_file():  # a clip of other frames than the cache's is refused by WithPoses
        return read_kitti_poses(path)
    seq = open_clip(clip, data_root, size=None)
    if method == "stereo_pnp":
        from baselines.stereo_pnp import run_stereo_pnp

        poses, _ = run_stereo_pnp(seq, progress=True)
    elif method == "stereo_ba":
        from hybrid_vo.eval.stereo_reference import stereo_reference

        poses, _ = stereo_reference(seq, progress=True)
    else:
        raise InputError(f"unknown reference {method!r} (choose from {', '.join(REFERENCES)})")
    write_kitti_poses(path, poses)  # atomic: an interrupted run leaves no half file
    return poses


def pair_scale_errors(ref: np.ndarray, est: np.ndarray) -> np.ndarray:
    """(M,) |t_est| / |t_ref| - 1 per frame pair where the reference moves 5 cm or more."""
    s = scale_errors(ref, est)
    return s.ratio_minus_one[s.valid]


def reference_accuracy(data_root: Path, method: str, cache: Path, clips=CLIPS) -> dict:
    """Per-pair scale error (%) of the stereo reference against the recorded ground truth on
    the ``clips`` that have it: the error bar of the raw drive's pseudo ground truth."""
    rows = {}
    for clip in clips:
        if clip.raw:
            continue
        seq = open_clip(clip, data_root, size=None)
        gt = np.linalg.inv(seq.poses[0]) @ seq.poses
        e = pair_scale_errors(gt, reference_poses(clip, data_root, method, cache))
        rows[clip.name] = {"pairs": int(e.size), "mean_abs_pct": float(100 * np.mean(np.abs(e))),
                           "mean_pct": float(100 * np.mean(e))}
    allv = [r["mean_abs_pct"] * r["pairs"] for r in rows.values()]
    n = sum(r["pairs"] for r in rows.values())
    rows["pooled"] = {"pairs": n, "mean_abs_pct": float(sum(allv) / n) if n else None,
                      "mean_pct": None}
    return rows


def run_real_benchmark(data_root: Path, weights: list[str], out: Path, methods=METHODS,
                       config: str | None = None, reference: str = "stereo_ba",
                       clips=CLIPS, preset: str = "default") -> dict:
    """Run ``methods`` on every clip with the out-of-sample depth weights (the pipeline preset
    ``preset``, then ``config`` on top); write OUT/real.md,
    OUT/real.json and each clip's compare outputs under OUT/<seq>/. Returns the results."""
    data_root, out = Path(data_root), Path(out)
    if reference not in REFERENCES:
        raise InputError(f"--reference: unknown reference {reference!r} (choose from {', '.join(REFERENCES)})")
    if not (data_root / "kitti").is_dir():
        raise InputError("no kitti/ folder here: give the development data root (it holds kitti/ "
                         "and kitti_raw/)", data_root)
    for w in weights:
        if not Path(w).is_file():
            raise InputError("depth weights not found", w)
    seen = {w: training_clips(w) for w in weights}
    cache = out / "reference"
    cache.mkdir(parents=True, exist_ok=True)
    res = {"reference": reference, "weights": list(weights), "preset": preset, "clips": {}}
    for n_clip, clip in enumerate(clips):
        w, oos = pick_weights(clip, list(weights), seen)
        seq = open_clip(clip, data_root)
        log.info(f"eval real: clip {n_clip + 1} of {len(clips)}, {clip.name} ({len(seq)} frames), depth "
                 f"{w}{'' if oos else ' (in-sample: every given weights read this clip)'}")
        if clip.raw:
            ref = reference_poses(clip, data_root, reference, cache)
            seq = WithPoses(seq, ref)
        ref_poses = np.linalg.inv(seq.poses[0]) @ seq.poses
        summ = run_compare(clip.seq, sequence=seq, methods=list(methods), out=out / clip.seq,
                           config=config, overrides={"depth.weights": str(w)}, plots=True,
                           progress=False, preset=preset)
        row = {"weights": str(w), "out_of_sample": oos, "pairs": len(seq) - 1,
               "path_length_m": summ["path_length_m"],
               "reference": reference if clip.raw else "ground truth", "methods": {}}
        for m in methods:
            r = summ["methods"].get(m, {})
            if "skipped" in r or m not in summ["methods"]:
                row["methods"][m] = {"skipped": r.get("skipped", "not run")}
                continue
            est = read_kitti_poses(out / clip.seq / m / f"{seq.name}.txt")
            est = np.linalg.inv(est[0]) @ est
            e = pair_scale_errors(ref_poses, est)
            row["methods"][m] = {"scale_err_pct": float(100 * np.mean(np.abs(e))) if e.size else None,
                                 "errors": [float(x) for x in e],
                                 **{k: r[k] for k in ("ok_pairs", "ok_scale_err_pct", "status_counts")
                                    if k in r}}
        res["clips"][clip.name] = row
    res["pooled"] = pooled(res["clips"], methods)
    res["reference_accuracy"] = reference_accuracy(data_root, reference, cache, clips)
    out.mkdir(parents=True, exist_ok=True)
    (out / "real.json").write_text(json.dumps(res, indent=2))
    (out / "real.md").write_text(format_real(res, methods) + "\n")
    return res


def pooled(clips: dict, methods) -> dict:
    """Per-pair scale error (%) pooled over the out-of-sample clips' pairs, per method."""
    out = {}
    for m in methods:
        v = [e for c in clips.values() if c["out_of_sample"]
             for e in c["methods"].get(m, {}).get("errors", [])]
        out[m] = {"pairs": len(v), "scale_err_pct": float(100 * np.mean(np.abs(v))) if v else None}
    return out


def format_real(res: dict, methods) -> str:
    """The benchmark as a Markdown table with its reference's error bar."""
    f = lambda v: "-" if v is None else f"{v:.1f}"
    head = ["clip", "pairs", "m", "depth weights", "out of sample"] + list(methods) + ["road: accepted, their error"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, c in res["clips"].items():
        road = c["methods"].get("road", {})
        acc = (f"{road['ok_pairs']} / {c['pairs']} at {f(road.get('ok_scale_err_pct'))}" if "ok_pairs" in road else "-")
        lines.append("| " + " | ".join(
            [name, str(c["pairs"]), f(c["path_length_m"]), "/".join(Path(c["weights"]).parts[-2:]),
             "yes" if c["out_of_sample"] else "**no**"]
            + [f(c["methods"].get(m, {}).get("scale_err_pct")) for m in methods] + [acc]) + " |")
    p = res["pooled"]
    n = max((p[m]["pairs"] for m in methods), default=0)
    lines.append("| " + " | ".join(["pooled, out of sample", str(n), "", "", ""]
                                   + [f(p[m]["scale_err_pct"]) for m in methods] + [""]) + " |")
    ra = res["reference_accuracy"]
    acc = ", ".join(f"{k} {v['mean_abs_pct']:.1f}" for k, v in ra.items() if v["mean_abs_pct"] is not None)
    return ("\n".join(lines) + "\n\nper-pair translation scale error |t| / |t_ref| - 1 (mean of "
            "absolute values, %; a stream's trajectory holds constant-velocity guesses where it refused "
            "a pair, the last column its own accepted pairs) against the recorded ground truth, or for "
            "the raw drive the stereo "
            f"reference ({res['reference']}, both cameras at full resolution); the monocular methods "
            f"read the left camera only. The reference's own per-pair error on the clips with ground "
            f"truth (%): {acc}.")
