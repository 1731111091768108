#!/usr/bin/env bash
# Reproduces the shipped learned flow hybrid_vo/weights/flow_synth_320x96.pt on a CPU:
#   exact flow of 6 synthetic worlds (seeds 0-5) + photometric loss on real KITTI pairs
#   (01 grey, 02, 08 colour); validation EPE on synthetic world 00 seed 1000. Wall-time limited.
# Usage: tools/train_flow.sh [OUT_DIR] [TIME_MIN]
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/flow_main}
TIME_MIN=${2:-24}
PY=${PY:-.venv/bin/python}
nice -n 10 .venv/bin/hybrid-vo train flow --out "$OUT" \
  --set time_limit_min="$TIME_MIN" --set epochs=40 --set threads=1 --set batch_size=4 \
  --set w_photo=0.1 --set synth_cache="${SYNTH_CACHE:-runs/synth_cache}" ${RESUME:+--resume}
"$PY" - "$OUT" <<'PYEOF'
import sys
from hybrid_vo.frontend.flow_train import export_flow_weights
out = sys.argv[1]
print("exported", export_flow_weights(f"{out}/last.pt", "hybrid_vo/weights/flow_synth_320x96.pt"))
PYEOF
