"""End-to-end frame rate of this checkout against a previous release, measured alternately.

The revision is extracted once per commit (``git archive``, under OUT/trees/). Both trees run
``hybrid-vo compare`` on the same sequence in turn - release, checkout, release, checkout ... -
``runs`` times each after one warm-up run of each (not counted: it renders the synthetic world
and exports the ONNX models into the caches). Each run is the whole process, start-up included,
as a user runs it, into an empty output folder (compare resumes from a previous run's
OUT/_state, which would time the resume). The ratio is the median of the per-round ratios, which
stays meaningful when the machine's speed drifts. Presets and a config apply to the checkout
only: the release runs its own defaults. The release runs on this checkout's Python environment.
"""
from __future__ import annotations

import os
import platform
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Callable

from hybrid_vo.errors import InputError
from hybrid_vo.io.atomic import write_json_atomic

REPO = Path(__file__).resolve().parents[2]   # the checkout this package runs from


@dataclass(frozen=True)
class ReleaseBench:
    """What to run: ``hybrid-vo compare`` of the release ``rev`` and of the checkout per preset."""
    rev: str
    runs: int = 3                     # counted runs of each side (at least 3)
    seq: str = "05"
    frames: str = "0:300"             # A:B, "" = the whole sequence
    root: str | None = None           # KITTI root; None = the synthetic world
    size: str = "320x96"
    methods: str = "fused"
    presets: tuple[str, ...] = ("default",)
    config: str | None = None         # the checkout's pipeline YAML, on top of the preset

    def __post_init__(self):
        if self.runs < 3:
            raise InputError(f"--runs must be at least 3, got {self.runs}")
        if not self.presets:
            raise InputError("--preset names no preset")


def machine() -> dict:
    """Processors this process may use, the CPU model and Python (figures compare on one machine only)."""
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


def release_tree(rev: str, trees: Path, repo: Path = REPO) -> tuple[Path, str]:
    """The tracked files of ``rev`` extracted under ``trees`` (once per commit) -> (path, sha)."""
    try:
        sha = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=repo, check=True,
                             capture_output=True, text=True).stdout.strip()
    except (subprocess.CalledProcessError, FileNotFoundError):
        raise InputError(f"--rev {rev!r} is no commit of {repo} (bench release needs a git checkout)")
    dest = trees / sha[:12]
    if not (dest / "hybrid_vo").is_dir():
        trees.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{sha[:12]}.", dir=trees))
        archive = subprocess.run(["git", "archive", "--format=tar", sha], cwd=repo, check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=archive, check=True)
        shutil.rmtree(dest, ignore_errors=True)
        tmp.rename(dest)                   # atomic: an interrupted extraction leaves no tree
    return dest, sha


def compare_command(b: ReleaseBench, out: Path, extra: list[str]) -> list[str]:
    """The ``python -m hybrid_vo compare`` argv of one side, writing into ``out``."""
    cmd = [sys.executable, "-m", "hybrid_vo", "compare", "--seq", b.seq, "--methods", b.methods,
           "--size", b.size, "--out", str(out), "--no-plots"]
    if b.frames:
        cmd += ["--frames", b.frames]
    if b.root:
        cmd += ["--root", str(Path(b.root).resolve())]
    return cmd + extra


def timed_run(cmd: list[str], tree: Path, log: IO) -> dict:
    """One whole process in ``tree`` (its hybrid_vo first on the path), its --out folder emptied
    first -> {"wall_s", "cpu_s"}."""
    shutil.rmtree(cmd[cmd.index("--out") + 1], ignore_errors=True)
    env = dict(os.environ, PYTHONPATH=str(tree))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=tree, env=env, stdout=log, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise InputError(f"{' '.join(cmd)} (in {tree}) exited {proc.returncode}; its output: {log.name}")
    return {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)}


def frames_of(out: Path) -> int:
    """Frames a finished compare run read (its summary.json)."""
    import json

    return int(json.loads((out / "summary.json").read_text())["n_frames"])


def bench_release(b: ReleaseBench, out: Path, progress: Callable[[str], None] = lambda s: None) -> dict:
    """Alternating runs of the release and the checkout's presets; the result is also OUT/bench.json."""
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    tree, sha = release_tree(b.rev, out / "trees")
    conf = ["--config", str(Path(b.config).resolve())] if b.config else []
    sides = {"release": (tree, compare_command(b, out / "release", []))}
    for pre in b.presets:
        sides[pre] = (REPO, compare_command(b, out / pre, ["--preset", pre] + conf))
    times: dict[str, list[dict]] = {k: [] for k in sides}
    with open(out / "runs.log", "w") as log:
        for rnd in range(b.runs + 1):           # round 0 warms the caches up
            for name, (root, cmd) in sides.items():
                r = timed_run(cmd, root, log)
                tag = "warm-up" if rnd == 0 else f"run {rnd}/{b.runs}"
                progress(f"{tag:>10} {name:>8}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU")
                if rnd:
                    times[name].append(r)
    n = frames_of(out / "release")
    if any(frames_of(out / pre) != n for pre in b.presets):
        raise InputError(f"the runs under {out} read different numbers of frames")
    med = {k: statistics.median(r["wall_s"] for r in v) for k, v in times.items()}
    ratio = {pre: statistics.median(r["wall_s"] / c["wall_s"] for r, c in zip(times["release"], times[pre]))
             for pre in b.presets}
    res = {"machine": machine(), "release": {"rev": b.rev, "sha": sha}, "sequence": b.seq, "frames": n,
           "size": b.size, "methods": b.methods, "presets": list(b.presets), "config": b.config, "runs": times,
           "median_wall_s": med, "median_fps": {k: n / v for k, v in med.items()},
           "speedup_median_of_rounds": ratio}
    write_json_atomic(out / "bench.json", res)
    return res


def format_release_bench(res: dict, runs: int) -> str:
    """The printed summary of :func:`bench_release`'s result."""
    m, n, rev, sha = res["machine"], res["frames"], res["release"]["rev"], res["release"]["sha"]
    lines = [f"{n} frames of {res['sequence']} at {res['size']}, methods {res['methods']}; {runs} alternating "
             f"runs each; {m['cores']} cores ({m['cpu']})"]
    for k, wall in res["median_wall_s"].items():
        label = f"release {rev} ({sha[:7]})" if k == "release" else f"checkout, preset {k}"
        speed = ("" if k == "release" else
                 f"   {res['speedup_median_of_rounds'][k]:.2f}x the release (median of the per-round ratios)")
        lines.append(f"  {label:<32} median {wall:6.1f} s   {n / wall:5.2f} frames/s (whole process){speed}")
    return "\n".join(lines)
