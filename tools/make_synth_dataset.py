"""Render a synthetic training/test set: several worlds (seeds) per KITTI sequence id.

    python tools/make_synth_dataset.py --out data/synth --split train --seeds 0,1,2
    python tools/make_synth_dataset.py --out data/synth --split test --seeds 0 --frames 600

Writes ROOT/seed_S/{sequences/NN, poses/NN.txt} (KITTI layout + depth_2/3, flow_2) and
ROOT/dataset.json. Sequences follow the real KITTI trajectories found in --poses (default:
$HYBRID_VO_KITTI/poses, else ../shared/data/kitti/poses next to the repository when present),
else generated KITTI-like ones. Resumable: re-running keeps every finished frame.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def main(argv=None) -> int:
    from hybrid_vo.cli.common import parse_size
    from hybrid_vo.errors import InputError
    from hybrid_vo.synth.dataset import SPLITS, default_pose_dir, generate_dataset

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path, help="dataset root")
    ap.add_argument("--split", default="train", help="train (00,02,08,09), test (03-07,10), all, "
                    "or a comma list of ids")
    ap.add_argument("--seeds", default="0,1,2", help="comma list of world seeds")
    ap.add_argument("--size", default="320x96")
    ap.add_argument("--frames", type=int, default=None, help="cap per sequence (its first N frames; the "
                    "world is laid along the whole trajectory)")
    ap.add_argument("--poses", type=Path, default=None, help="folder of KITTI pose files NN.txt to follow")
    ap.add_argument("--generated", action="store_true", help="ignore KITTI poses: generated trajectories only")
    ap.add_argument("--moving-cars", type=int, default=0, help="cars on the other lanes per 1000 frames")
    ap.add_argument("--supersample", type=int, default=1, help="s x s colour rays per pixel (anti-aliasing)")
    args = ap.parse_args(argv)
    try:
        size = parse_size(args.size)
        seqs = SPLITS.get(args.split) or tuple(s.strip() for s in args.split.split(",") if s.strip())
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
        pose_dir = None
        if not args.generated:
            pose_dir = args.poses or default_pose_dir()
            shared = REPO.parent / "shared" / "data" / "kitti" / "poses"
            if pose_dir is None and shared.is_dir():
                pose_dir = shared
        print(f"make_synth_dataset: sequences {','.join(seqs)}, seeds {seeds}, {size[0]}x{size[1]}, "
              f"trajectories from {pose_dir or 'the generator'}", file=sys.stderr)
        roots = generate_dataset(args.out, seqs, seeds, size=size, n_frames=args.frames, pose_dir=pose_dir,
                                 moving_cars=args.moving_cars, supersample=args.supersample)
    except (InputError, ValueError) as exc:
        print(f"make_synth_dataset: error: {exc}", file=sys.stderr)
        return 2
    for r in roots:
        print(r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
