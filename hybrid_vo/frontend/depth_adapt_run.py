"""Test-time adaptation of the depth network run on a sequence (``depth.adapt``): its frames at
the network's size, the pairs' motions from the unadapted depth, the offline or online blocks,
and the adapted weights, report and resumable state in OUT/depth_adapt/. The adaptation itself
(losses and loop over tensors) is :mod:`hybrid_vo.frontend.depth_adapt`."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hybrid_vo.frontend.depth_adapt import ADAPT_VERSION, adapt_depth_net, metric_depth, motion_from_T_rel
from hybrid_vo.frontend.flow import flow_estimator_from_config, to_grey
from hybrid_vo.io.atomic import write_json_atomic
from hybrid_vo.training.checkpoint import file_digest, save_checkpoint

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AdaptedDepth:
    """The weights an adaptation wrote: ``weights`` the final ones (they saw the whole
    sequence: ``hybrid-vo map --depth-weights``), ``blocks`` (first frame index, weights) in
    frame order, frame k's depth from the last block starting at or before k (offline: one
    block, the final weights)."""

    weights: Path
    blocks: tuple[tuple[int, Path], ...]
    report: dict = dataclasses.field(default_factory=dict)   # report.json: steps, seconds, scale, ...

    def summary(self, n_frames: int) -> dict:
        """The figures a run's summary.json keeps: steps, seconds (and per frame of the
        sequence), the scale found, road height / camera height before and after, blocks."""
        r = self.report
        sec = float(r.get("seconds", float("nan")))
        return {"steps": r.get("steps"), "seconds": sec, "seconds_per_frame": sec / max(n_frames, 1),
                "scale": r.get("scale"), "height_ratio_before": r.get("height_ratio_before"),
                "height_ratio_after": r.get("height_ratio_after"), "window": r.get("window"),
                "blocks": len(self.blocks), "weights": str(self.weights)}


def online_blocks(n: int, window: int) -> list[tuple[int, int, int]]:
    """(first, end, lo) per block of an n-frame sequence: frames first..end-1 take their depth
    from weights adapted on frames lo..end (inclusive, clipped to n - 1), so frame k's weights
    saw no frame after k + window. window 0: one block, all frames."""
    if window <= 0 or window >= n:
        return [(0, n, 0)]
    return [(a, min(a + window, n), max(0, a - window)) for a in range(0, n, window)]


def sequence_motions(images_u8: list, depths: list, intr, pnp_cfg, flow_est) -> list:
    """N-1 :class:`PairMotion` (None where the pair fails) from the pipeline's PnP on the
    given metric depths (H, W) of frames 0..N-2 and the flow of each pair (forward and
    backward). images_u8: N (H, W, 3) uint8 at the intrinsics' size."""
    from hybrid_vo.geometry.pnp import estimate_relative_pose

    out = []
    for k in range(len(images_u8) - 1):
        a, b = images_u8[k], images_u8[k + 1]
        fw, bw = flow_est(a, b), flow_est(b, a)
        p = estimate_relative_pose(fw, depths[k], intr, flow_bw=bw, cfg=pnp_cfg,
                                   grey_k=to_grey(a), grey_k1=to_grey(b))
        out.append(motion_from_T_rel(p.T_rel) if p.ok else None)
    return out


def adapted_weights_path(out_dir: str | Path) -> Path:
    """Where :func:`adapt_for_sequence` writes the final adapted weights under ``out_dir``."""
    return Path(out_dir) / "depth_adapt" / "weights.pt"


def adapt_for_sequence(seq, cfg, out_dir: str | Path, notes: list | None = None) -> AdaptedDepth:
    """Adapt the configured depth network (``cfg``: a PipelineConfig) to ``seq``; the weights
    go to ``out_dir/depth_adapt/`` (``weights.pt``, the online mode's ``block_NNN.pt``, with
    ``report.json`` and the resumable ``state.pt`` beside them). Reads only the sequence's left
    images and intrinsics. A finished adaptation of the same sequence and settings is reused;
    an interrupted one resumes."""
    import torch

    from hybrid_vo.frontend.depth import DEFAULT_WEIGHTS, load_depth_net
    from hybrid_vo.road import normal_from_pitch, road_camera, road_region

    acfg = cfg.depth.adapt
    src = Path(cfg.depth.weights) if cfg.depth.weights else DEFAULT_WEIGHTS
    cam_h, pitch = road_camera(seq.source, cfg.road.camera_height_m, cfg.road.pitch_rad, seq.rig_pitch_rad)
    digest = _adapt_digest(seq, cfg, file_digest(src), cam_h, pitch)
    weights_out = adapted_weights_path(out_dir)
    folder = weights_out.parent
    state, report_path = folder / "state.pt", folder / "report.json"
    done = _finished(report_path, digest)
    if done is not None:
        return done
    net, ck = load_depth_net(src)
    net = net.float()
    f0_unadapted = net.f0
    (w, h), intr_net, imgs = _network_frames(seq, ck)
    images_u8 = torch.from_numpy(np.stack(imgs).transpose(0, 3, 1, 2).copy())   # (N, 3, H, W)
    normal = normal_from_pitch(pitch)
    region = road_region(intr_net, dataclasses.replace(cfg.road.fit, camera_height_m=cam_h, pitch_rad=pitch), normal)
    depths = _unadapted_depths(net, images_u8, intr_net.fx / net.f0, cfg.depth.learned_max_depth)
    motions = sequence_motions(imgs, depths, intr_net, cfg.pnp, flow_estimator_from_config(cfg.flow))
    plan = online_blocks(len(seq), acfg.window)
    run = _Run(seq.name, src, digest, ck, (w, h), intr_net, images_u8, motions, region.mask, normal, cam_h, acfg,
               state, cfg.run.progress, f0_unadapted, len(plan))
    blocks, reports = [], []
    for j, (first, end, lo) in enumerate(plan):
        path = weights_out if len(plan) == 1 else folder / f"block_{j:03d}.pt"
        done_report = _finished_block(path, f"{digest}:{j}")
        if done_report is not None:      # a resumed run: this block finished before
            net, _ = load_depth_net(path)
            net = net.float()
            reports.append(done_report)
        else:
            reports.append(_adapt_block(run, net, j, first, end, lo, path))
        blocks.append((first, path))
    if len(plan) > 1:
        _copy_atomic(blocks[-1][1], weights_out)   # the final weights saw the whole sequence
    rep = _summary(digest, src, cam_h, pitch, motions, acfg.window, f0_unadapted / net.f0, reports, blocks)
    write_json_atomic(report_path, rep)
    msg = (f"depth adapted to {seq.name}: {rep['steps']} steps in {len(blocks)} block(s) in "
           f"{rep['seconds']:.1f} s, road height / camera height {rep['height_ratio_before']:.3f} -> "
           f"{rep['height_ratio_after']:.3f} ({weights_out})")
    log.info(f"hybrid-vo: {msg}")
    if notes is not None:
        notes.append(msg)
    return AdaptedDepth(weights_out, tuple(blocks), rep)


@dataclass(frozen=True)
class _Run:
    """What every block of one adaptation shares."""

    sequence: str
    src: Path
    digest: str
    ck: dict
    size: tuple[int, int]
    intr_net: object
    images_u8: object          # (N, 3, H, W) uint8 torch tensor at the network's size
    motions: list
    road_mask: np.ndarray
    normal: np.ndarray
    cam_h: float
    acfg: object               # DepthAdaptConfig
    state: Path
    progress: bool
    f0_unadapted: float
    n_blocks: int


def _adapt_block(run: _Run, net, j: int, first: int, end: int, lo: int, path: Path) -> dict:
    """Adapt ``net`` (in place) on block j (frames lo..end: the block's own and its
    look-ahead), save it to ``path`` and return the block's report."""
    hi = min(end + 1, run.images_u8.shape[0])
    # the motions' lengths in the scale of the network as this block starts
    s = run.f0_unadapted / net.f0
    mots = [None if m is None else dataclasses.replace(m, length=m.length * s) for m in run.motions[lo:hi - 1]]
    if run.n_blocks > 1:
        log.info(f"hybrid-vo: depth adapt block {j + 1} of {run.n_blocks} (frames {lo}..{hi - 1})")
    tag = f"{run.digest}:{j}"
    report = adapt_depth_net(net, run.images_u8[lo:hi].float().div_(255.0), run.intr_net.K, mots, run.road_mask,
                             run.normal, run.cam_h, dataclasses.replace(run.acfg, seed=run.acfg.seed + j),
                             state_path=run.state, state_tag=tag, progress=run.progress)
    rep = {"block": j, "frames": [first, end - 1], "trained_on": [lo, hi - 1], **report.as_dict()}
    ex = dict(dict(run.ck.get("extra") or {}), size=list(run.size),
              adapted={"sequence": run.sequence, "digest": run.digest, "tag": tag, "from": str(run.src), "report": rep})
    save_checkpoint(path, net, None, run.ck.get("epoch", 0), run.ck.get("config"), net.arch(), extra=ex)
    return rep


def _copy_atomic(src: Path, dst: Path) -> None:
    import shutil

    tmp = dst.with_name(f".{dst.name}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def _network_frames(seq, ck: dict):
    """((w, h) the network's input size from its checkpoint, the intrinsics at that size, every
    frame of ``seq`` at that size (H, W, 3) uint8)."""
    from hybrid_vo.frontend.depth import network_image

    size = (ck.get("extra") or {}).get("size") or ((ck.get("config") or {}).get("data") or {}).get("size") or [320, 96]
    w, h = int(size[0]), int(size[1])
    intr_net = seq.intrinsics.scaled(w, h)  # the network's input size (the same at 320x96)
    return (w, h), intr_net, [np.ascontiguousarray(network_image(seq.image(i), (w, h))) for i in range(len(seq))]


def _adapt_digest(seq, cfg, weights_digest: str, cam_h: float, pitch: float) -> str:
    """12 hex digits of everything an adaptation depends on (a finished one of the same digest
    is reused)."""
    key = {"version": ADAPT_VERSION, "adapt": dataclasses.asdict(cfg.depth.adapt), "weights": weights_digest,
           "flow": dataclasses.asdict(cfg.flow), "pnp": dataclasses.asdict(cfg.pnp),
           "sequence": seq.name, "camera": int(seq.camera), "source": seq.source, "size": list(seq.size),
           "frames": [int(seq.frame_ids[0]), int(seq.frame_ids[-1])], "road_camera": [cam_h, pitch],
           "road_region": dataclasses.asdict(cfg.road.fit)}
    return hashlib.sha1(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _unadapted_depths(net, images_u8, f_ratio: float, max_depth: float) -> list[np.ndarray]:
    """The network's metric depth of every frame ((H, W) float32, 0 at or beyond ``max_depth``),
    in batches of 8: the scale the motions' lengths are measured in."""
    import torch

    depths = []
    with torch.no_grad():
        for i in range(0, images_u8.shape[0], 8):
            d = metric_depth(net(images_u8[i:i + 8].float().div_(255.0))[0][:, :1], f_ratio)
            d[d >= max_depth] = 0.0
            depths.extend(x[0].numpy() for x in d)
    return depths


def _summary(digest: str, src: Path, cam_h: float, pitch: float, motions: list, window: int, scale: float,
             reports: list, blocks: list) -> dict:
    """report.json of an adaptation: its blocks' reports and the totals."""
    last = reports[-1]
    return {"digest": digest, "from_weights": str(src), "camera_height_m": cam_h, "pitch_rad": pitch,
            "pairs_with_motion": int(sum(m is not None for m in motions)), "window": window,
            "scale": float(scale), "steps": int(sum(r["steps"] for r in reports)),
            "seconds": float(sum(r["seconds"] for r in reports)), "targets": last["targets"],
            "height_ratio_before": reports[0]["height_ratio_before"],
            "height_ratio_after": last["height_ratio_after"],
            "lengths": last["lengths"] if len(blocks) == 1 else None,
            "blocks": [dict(r, weights=str(p)) for r, (_, p) in zip(reports, blocks)]}


def _finished(report_path: Path, digest: str) -> AdaptedDepth | None:
    """The adaptation that ``report_path`` records, when it is of this run and its files exist."""
    try:
        rep = json.loads(report_path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if rep.get("digest") != digest:
        return None
    weights = adapted_weights_path(report_path.parent.parent)
    blocks = tuple((int(b["frames"][0]), Path(b["weights"])) for b in rep.get("blocks") or [])
    if not blocks or not weights.is_file() or not all(p.is_file() for _, p in blocks):
        return None
    return AdaptedDepth(weights, blocks, rep)


def _finished_block(path: Path, tag: str) -> dict | None:
    """The report of block ``tag`` when ``path`` holds its finished weights, else None."""
    import torch

    if not path.is_file():
        return None
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception:  # noqa: BLE001 - a torn file is redone, not trusted
        return None
    adapted = (ck.get("extra") or {}).get("adapted") or {}
    return adapted.get("report") if adapted.get("tag") == tag else None
