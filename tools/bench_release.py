#!/usr/bin/env python
"""End-to-end frame rate of this checkout against a previous release, measured alternately.

Extracts the revision ``--rev`` (``git archive``, once per commit, under OUT/trees/) and runs
``hybrid-vo compare`` of both trees on the same sequence in turn - release, checkout, release,
checkout ... - ``--runs`` times each after one warm-up run of each (not counted: it renders the
synthetic world and exports the ONNX models into the caches). Each run is the whole process,
start-up included, as a user runs it, into an empty output folder (compare resumes from a
previous run's OUT/_state, which would time the resume). Prints the median wall seconds and frames/s of both, the
median of the per-round ratios (alternation keeps the ratio meaningful when the machine's speed
drifts) and the machine (processors this process may use, CPU model); writes OUT/bench.json.

    python tools/bench_release.py --rev 05c3b44                       # synthetic 05, 300 frames, fused
    python tools/bench_release.py --rev 05c3b44 --preset fast,default,accurate --runs 3
    python tools/bench_release.py --rev 05c3b44 --methods fused --frames 0:100 --size 640x192

``--preset`` (and ``--config``) apply to the checkout only: the release runs its own defaults.
With several presets (comma list) each round runs the release and then the checkout with each
preset, and each preset gets its ratio against the release.
The release tree runs on this checkout's Python environment (same packages).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def machine() -> dict:
    """Processors this process may use and the CPU model (figures are only comparable on one machine)."""
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cores": cores, "cpu": model, "python": platform.python_version()}


def release_tree(rev: str, trees: Path) -> tuple[Path, str]:
    """The tracked files of ``rev`` extracted under ``trees`` (once per commit) -> (path, sha)."""
    try:
        sha = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=REPO, check=True,
                             capture_output=True, text=True).stdout.strip()
    except subprocess.CalledProcessError:
        raise SystemExit(f"bench_release: error: {rev!r} is no commit of {REPO}")
    dest = trees / sha[:12]
    if not (dest / "hybrid_vo").is_dir():
        trees.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{sha[:12]}.", dir=trees))
        archive = subprocess.run(["git", "archive", "--format=tar", sha], cwd=REPO, check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        shutil.rmtree(dest, ignore_errors=True)
        tmp.rename(dest)                   # atomic: an interrupted extraction leaves no tree
    return dest, sha


def compare_command(args, out: Path, extra: list[str]) -> list[str]:
    cmd = [sys.executable, "-m", "hybrid_vo", "compare", "--seq", args.seq, "--methods", args.methods,
           "--size", args.size, "--out", str(out), "--no-plots"]
    if args.frames:
        cmd += ["--frames", args.frames]
    if args.root:
        cmd += ["--root", str(Path(args.root).resolve())]
    return cmd + extra


def timed_run(cmd: list[str], tree: Path, log) -> dict:
    """One whole process in ``tree`` (its hybrid_vo first on the path), its --out folder emptied
    first: wall and CPU seconds."""
    shutil.rmtree(cmd[cmd.index("--out") + 1], ignore_errors=True)
    env = dict(os.environ, PYTHONPATH=str(tree))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tree, env=env, stdout=log, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"bench_release: error: {' '.join(cmd)} (in {tree}) exited {proc.returncode}; "
                         f"its output: {log.name}")
    return {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)}


def frames_of(out: Path) -> int:
    return int(json.loads((out / "summary.json").read_text())["n_frames"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rev", required=True, help="the previous release (a git revision)")
    ap.add_argument("--runs", type=int, default=3, help="counted runs of each (at least 3)")
    ap.add_argument("--seq", default="05")
    ap.add_argument("--frames", default="0:300", help="A:B ('' = the whole sequence)")
    ap.add_argument("--root", default=None, help="KITTI root (default: the synthetic world)")
    ap.add_argument("--size", default="320x96")
    ap.add_argument("--methods", default="fused")
    ap.add_argument("--preset", default="default", help="the checkout's pipeline preset(s), comma list")
    ap.add_argument("--config", default=None, help="the checkout's pipeline YAML (on top of the preset)")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_release"))
    a = ap.parse_args(argv)
    if a.runs < 3:
        ap.error("--runs must be at least 3")
    out = a.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    tree, sha = release_tree(a.rev, out / "trees")
    presets = [x.strip() for x in a.preset.split(",") if x.strip()]
    conf = ["--config", str(Path(a.config).resolve())] if a.config else []
    sides = {"release": (tree, compare_command(a, out / "release", []))}
    for pre in presets:
        sides[pre] = (REPO, compare_command(a, out / pre, ["--preset", pre] + conf))
    times: dict[str, list[dict]] = {k: [] for k in sides}
    with open(out / "runs.log", "w") as log:
        for rnd in range(a.runs + 1):           # round 0 warms the caches up
            for name, (root, cmd) in sides.items():
                r = timed_run(cmd, root, log)
                tag = "warm-up" if rnd == 0 else f"run {rnd}/{a.runs}"
                print(f"{tag:>10} {name:>8}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU",
                      file=sys.stderr, flush=True)
                if rnd:
                    times[name].append(r)
    n = frames_of(out / "release")
    if any(frames_of(out / pre) != n for pre in presets):
        raise SystemExit("bench_release: error: the runs read different numbers of frames")
    med = {k: statistics.median(r["wall_s"] for r in v) for k, v in times.items()}
    ratio = {pre: statistics.median(b["wall_s"] / c["wall_s"] for b, c in zip(times["release"], times[pre]))
             for pre in presets}
    res = {"machine": machine(), "release": {"rev": a.rev, "sha": sha}, "sequence": a.seq, "frames": n,
           "size": a.size, "methods": a.methods, "presets": presets, "config": a.config, "runs": times,
           "median_wall_s": med, "median_fps": {k: n / v for k, v in med.items()},
           "speedup_median_of_rounds": ratio}
    (out / "bench.json").write_text(json.dumps(res, indent=1))
    m = res["machine"]
    print(f"{n} frames of {a.seq} at {a.size}, methods {a.methods}; {a.runs} alternating runs each; "
          f"{m['cores']} cores ({m['cpu']})")
    for k in sides:
        label = f"release {a.rev} ({sha[:7]})" if k == "release" else f"checkout, preset {k}"
        speed = "" if k == "release" else f"   {ratio[k]:.2f}x the release (median of the per-round ratios)"
        print(f"  {label:<32} median {med[k]:6.1f} s   {n / med[k]:5.2f} frames/s (whole process){speed}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
