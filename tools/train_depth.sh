#!/usr/bin/env bash
# Reproduces the shipped depth weights hybrid_vo/weights/depth_kitti_320x96.pt on a CPU: the
# recipe hybrid_vo/recipes/depth_kitti_320x96.yaml (what it trains on is said there), with
# the wall-time limit TIME_MIN minutes and the synthetic cache $SYNTH_CACHE on top, then
# exports the last checkpoint (the end of the cosine schedule) into hybrid_vo/weights/.
# Usage: tools/train_depth.sh [OUT_DIR] [TIME_MIN]      (RESUME=1 continues OUT_DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/depth_main}
TIME_MIN=${2:-80}
PY=${PY:-.venv/bin/python}
nice -n 10 .venv/bin/hybrid-vo train depth --config hybrid_vo/recipes/depth_kitti_320x96.yaml --out "$OUT" \
  --set time_limit_min="$TIME_MIN" --set data.synth_cache="${SYNTH_CACHE:-runs/synth_cache}" \
  ${RESUME:+--resume}
"$PY" - "$OUT" <<'PYEOF'
import sys
from hybrid_vo.frontend.depth import export_depth_weights
out = sys.argv[1]
p = export_depth_weights(f"{out}/last.pt", "hybrid_vo/weights/depth_kitti_320x96.pt")
print("exported", p)
PYEOF
