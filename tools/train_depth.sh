#!/usr/bin/env bash
# Reproduces the shipped depth weights hybrid_vo/weights/depth_kitti_320x96.pt on a CPU:
#   all four modes (stereo self-supervision on KITTI odometry 01/02/08 + raw drive 0001,
#   SGBM teacher, synthetic exact depth, monocular video with gt poses), validation on 09,
#   KITTI 00 held out for tools/eval_depth.py. Wall-time limited (TIME_MIN minutes).
# Usage: tools/train_depth.sh [OUT_DIR] [TIME_MIN]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/depth_main}
TIME_MIN=${2:-30}
PY=${PY:-.venv/bin/python}
nice -n 10 .venv/bin/hybrid-vo train depth --out "$OUT" \
  --set time_limit_min="$TIME_MIN" --set epochs=100 --set threads=2 --set batch_size=3 \
  --set crop_width=192 --set data.synth_cache="${SYNTH_CACHE:-runs/synth_cache}" --set w_stereo=1.0 --set w_sgbm=1.0 --set w_synth=1.0 --set w_mono=0.5 \
  ${RESUME:+--resume}
"$PY" - "$OUT" <<'PYEOF'
import sys
from hybrid_vo.frontend.depth import export_depth_weights
out = sys.argv[1]
p = export_depth_weights(f"{out}/best.pt", "hybrid_vo/weights/depth_kitti_320x96.pt")
print("exported", p)
PYEOF
