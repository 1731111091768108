#!/usr/bin/env bash
# Small ablation of the depth training modes at an equal number of optimiser steps:
# each mode alone and all together, run side by side (one thread each), then scored with
# tools/eval_depth.py (last checkpoint of each run; KITTI 00 velodyne + synthetic test worlds).
# Usage: tools/ablate_depth.sh [STEPS] [OUT]
set -euo pipefail
cd "$(dirname "$0")/.."
STEPS=${1:-60}
OUT=${2:-runs/ablate_depth}
PY=${PY:-.venv/bin/python}
COMMON="--set max_steps=$STEPS --set epochs=100 --set threads=1 --set batch_size=3 --set crop_width=192 --set data.synth_cache=runs/synth_cache"
declare -A MODES=(
  [stereo]="--set w_stereo=1 --set w_sgbm=0 --set w_synth=0 --set w_mono=0"
  [sgbm]="--set w_stereo=0 --set w_sgbm=1 --set w_synth=0 --set w_mono=0"
  [synth]="--set w_stereo=0 --set w_sgbm=0 --set w_synth=1 --set w_mono=0"
  [mono]="--set w_stereo=0 --set w_sgbm=0 --set w_synth=0 --set w_mono=1"
  [all]="--set w_stereo=1 --set w_sgbm=1 --set w_synth=1 --set w_mono=0.5"
)
mkdir -p "$OUT"
pids=()
for m in "${!MODES[@]}"; do
  nice -n 10 .venv/bin/hybrid-vo train depth --out "$OUT/$m" $COMMON ${MODES[$m]} > "$OUT/$m.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; done
for m in "${!MODES[@]}"; do
  nice -n 10 "$PY" tools/eval_depth.py --weights "$OUT/$m/last.pt" --no-sgbm --out "$OUT/$m/eval" > "$OUT/$m/eval.txt" 2>&1
done
"$PY" - "$OUT" <<'PYEOF'
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
rows = {}
for d in sorted(p for p in out.iterdir() if (p / "eval" / "eval_depth.json").is_file()):
    r = json.loads((d / "eval" / "eval_depth.json").read_text())["results"]
    rows[d.name] = {k: {m: r[k][m] for m in ("metric", "median_scaled")} for k in r}
(out / "ablation.json").write_text(json.dumps(rows, indent=2))
print(f"{'mode':8s} {'set':28s} {'AbsRel':>7s} {'d<1.25':>7s} {'RMSE':>7s} | {'AbsRel_med':>10s} {'d<1.25_med':>10s}")
for mode, r in rows.items():
    for k, v in r.items():
        a, b = v["metric"], v["median_scaled"]
        print(f"{mode:8s} {k:28s} {a['abs_rel']:7.3f} {a['a1']:7.3f} {a['rmse']:7.2f} | {b['abs_rel']:10.3f} {b['a1']:10.3f}")
PYEOF
