#!/usr/bin/env bash
# `make demo-pipeline`: the whole moved-camera experiment at its smallest budget (a few minutes on a laptop CPU):
# records a multiview buttons3d dataset (on the scene with the landmark, the default), trains the reference, mixing
# and LPAF policies through the three lerobot-train stages, measures the paired-view offline error and a
# closed-loop viewpoint sweep, and prints the report. Re-running continues where it stopped. The smoke budget
# trains for a few gradient steps only: it shows the pipeline, not the effect (`make demo` shows that, with the
# shipped policies).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/demo_pipeline}
.venv/bin/lpaf-reproduce --task buttons3d --budget smoke --device cpu --output-dir "$OUT" \
  --policies reference,mixing,lpaf_mlp,lpaf_warp
echo
cat "$OUT/results.md"
echo
echo "What it did (under $OUT):"
echo "  data/train, data/probe        LeRobotDatasets recorded by lpaf-record (6 camera streams + state/action/task)"
echo "  train/<policy>/checkpoints    lerobot-train runs (stage 1, 2, 3 chained with --policy.path)"
echo "  offline/offline_error.{json,png}   paired-view offline action error per azimuth"
echo "  sweep/results.{json,csv}, sweep/success_vs_azimuth.png   closed-loop success per azimuth (lerobot-eval rollouts)"
echo "  logs/                         every command that ran, with its output"
