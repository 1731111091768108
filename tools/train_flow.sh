#!/usr/bin/env bash
# Reproduces the shipped learned flow hybrid_vo/weights/flow_synth_320x96.pt on a CPU: the
# recipe hybrid_vo/recipes/flow_synth_320x96.yaml (what it trains on is said there), with
# the wall-time limit TIME_MIN minutes and the synthetic cache $SYNTH_CACHE on top, then
# exports the last checkpoint into hybrid_vo/weights/.
# Usage: tools/train_flow.sh [OUT_DIR] [TIME_MIN]      (RESUME=1 continues OUT_DIR)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/flow_main}
TIME_MIN=${2:-24}
PY=${PY:-.venv/bin/python}
nice -n 10 .venv/bin/hybrid-vo train flow --config hybrid_vo/recipes/flow_synth_320x96.yaml --out "$OUT" \
  --set time_limit_min="$TIME_MIN" --set synth_cache="${SYNTH_CACHE:-runs/synth_cache}" ${RESUME:+--resume}
"$PY" - "$OUT" <<'PYEOF'
import sys
from hybrid_vo.frontend.flow_train import export_flow_weights
out = sys.argv[1]
print("exported", export_flow_weights(f"{out}/last.pt", "hybrid_vo/weights/flow_synth_320x96.pt"))
PYEOF
