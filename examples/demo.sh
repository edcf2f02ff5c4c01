#!/usr/bin/env bash
# `make demo`: the effect first, then how it is made.
#
# 1. Evaluates the policies shipped in examples/checkpoints/buttons3d_regressor_3seeds/seed0 (trained by lpaf-reproduce at the
#    full budget; each folder's README.md is its model card: command, commits, measured results) with the global
#    camera moved to -90, -45, 0, 45 and 90 degrees, 10 episodes each, the same episodes for every policy, with
#    lerobot-eval's rollout code, on the scene they were trained on: the one with the landmark behind the far wall,
#    the envs' default (--env.landmark=true; the cells are the same with or without the flag, so a re-run reuses
#    them). Prints the success table and where the rollout videos and the plot are.
# 2. Says how to run the pipeline that makes such policies (record, the three lerobot-train stages, evaluate) on
#    freshly recorded data at the smoke budget: `make demo-pipeline`.
# Re-running reuses the cells already evaluated.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-runs/demo}
CKPTS=examples/checkpoints/buttons3d_regressor_3seeds/seed0
labels=()
for name in reference mixing $(ls "$CKPTS" | grep -v -x -e reference -e mixing); do
  [[ -f $CKPTS/$name/config.json ]] && labels+=("$name")
done
if [[ ${#labels[@]} -eq 0 ]]; then
  echo "error: no shipped checkpoints under $CKPTS (expected <policy>/config.json folders)" >&2
  exit 1
fi
paths=$(printf "$CKPTS/%s," "${labels[@]}")
.venv/bin/lpaf-sweep --policy.path="${paths%,}" --labels="$(IFS=,; echo "${labels[*]}")" \
  --env.type=buttons3d --azimuths=-90,-45,0,45,90 --n-episodes=10 --seed=900000 \
  --eval.batch_size=10 --max-videos=1 --policy.device=cpu --output-dir="$OUT/effect"
echo
echo "Per azimuth: $OUT/effect/results.csv; plot: $OUT/effect/success_vs_azimuth.png"
echo "One rollout per policy and camera position: $OUT/effect/videos/<policy>/<view>/*.mp4"
echo
echo "How these policies are made (record a multiview dataset, train the three stages with lerobot-train,"
echo "evaluate), on fresh data at the smoke budget in about 5 minutes:  make demo-pipeline"
