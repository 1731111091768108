#!/usr/bin/env bash
# Reproduces the shipped depth weights hybrid_vo/weights/depth_kitti_320x96.pt on a CPU, in two
# stages (what each trains on is said in its recipe):
#   1. hybrid_vo/recipes/depth_kitti_320x96.yaml from scratch into OUT/stage1;
#   2. hybrid_vo/recipes/depth_kitti_320x96_stage2.yaml, fine-tuned from OUT/stage1/last.pt,
#      into OUT/stage2;
# then exports 0.25 * stage 1 + 0.75 * stage 2 (the weight-space blend chosen on the runs'
# validation sets; the model card) into hybrid_vo/weights/. Each stage has the wall-time limit
# TIME_MIN minutes and the synthetic cache $SYNTH_CACHE on top.
# Usage: tools/train_depth.sh [OUT_DIR] [TIME_MIN]      (RESUME=1 continues OUT_DIR's stages;
#        STAGE1=PATH skips stage 1 and fine-tunes from that checkpoint instead)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/depth_main}
TIME_MIN=${2:-80}
PY=${PY:-.venv/bin/python}
ALPHA=${ALPHA:-0.75}
train() {   # train RECIPE OUT_DIR [--set ...]
  local recipe=$1 out=$2; shift 2
  nice -n 10 .venv/bin/hybrid-vo train depth --config "hybrid_vo/recipes/$recipe.yaml" --out "$out" \
    --set time_limit_min="$TIME_MIN" --set data.synth_cache="${SYNTH_CACHE:-runs/synth_cache}" \
    ${RESUME:+--resume} "$@"
}
START=${STAGE1:-}
if [ -z "$START" ]; then
  train depth_kitti_320x96 "$OUT/stage1"
  START="$OUT/stage1/last.pt"
fi
train depth_kitti_320x96_stage2 "$OUT/stage2" --set init_weights="$START"
"$PY" - "$OUT/stage2/last.pt" "$START" "$ALPHA" <<'PYEOF'
import sys
from hybrid_vo.frontend.depth import export_depth_weights
end, start, alpha = sys.argv[1], sys.argv[2], float(sys.argv[3])
p = export_depth_weights(end, "hybrid_vo/weights/depth_kitti_320x96.pt", start=start, alpha=alpha)
print("exported", p, f"= {1 - alpha:g} * {start} + {alpha:g} * {end}")
PYEOF
