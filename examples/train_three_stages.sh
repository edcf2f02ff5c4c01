#!/usr/bin/env bash
# Train an LPAF policy in its three stages with lerobot-train, chaining them through --policy.path.
#
#   examples/train_three_stages.sh DATASET_ROOT OUT_DIR [SIM] [extra lerobot-train flags...]
#
# DATASET_ROOT: a multi-view dataset recorded by lpaf-record (with meta/lpaf_cameras.json).
# OUT_DIR:      where the three runs go: OUT_DIR/stage1_action, OUT_DIR/stage2_fusion, OUT_DIR/stage3_joint
#               (each a normal lerobot-train output dir; the final policy is
#               OUT_DIR/stage3_joint/checkpoints/last/pretrained_model).
# SIM:          buttons3d or pusht3d (picks configs/<SIM>/stage*.json); default: guessed from DATASET_ROOT.
# Extra flags go to every stage, after the config file (e.g. --steps=200 --batch_size=16 for a quick run).
#
# A stage whose output dir already holds a finished checkpoint is skipped, so the script can be re-run after
# an interruption; an interrupted stage is resumed with lerobot-train's --resume=true.
set -euo pipefail

if [[ $# -lt 2 ]]; then
  sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//'
  exit 2
fi
DATASET_ROOT=$1
OUT_DIR=$2
shift 2
SIM=""
if [[ $# -gt 0 && $1 != --* ]]; then SIM=$1; shift; fi
if [[ -z $SIM ]]; then
  case "$DATASET_ROOT" in
    *pusht*) SIM=pusht3d ;;
    *button*) SIM=buttons3d ;;
    *) echo "error: cannot guess SIM from '$DATASET_ROOT'; pass buttons3d or pusht3d as 3rd argument" >&2; exit 2 ;;
  esac
fi
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
CONFIGS=$HERE/configs/$SIM
[[ -d $CONFIGS ]] || { echo "error: no configs for SIM='$SIM' under $HERE/configs (buttons3d, pusht3d)" >&2; exit 2; }
[[ -f $DATASET_ROOT/meta/info.json ]] || { echo "error: $DATASET_ROOT is not a LeRobotDataset (no meta/info.json)" >&2; exit 2; }
[[ -f $DATASET_ROOT/meta/lpaf_cameras.json ]] || echo "warning: $DATASET_ROOT has no meta/lpaf_cameras.json; stages 2-3 need auxiliary cameras" >&2

TRAIN=${LEROBOT_TRAIN:-lerobot-train}
REPO_ID=local/$(basename "$DATASET_ROOT")
mkdir -p "$OUT_DIR"

run_stage() {  # run_stage NAME [policy.path]
  local name=$1 path=${2:-} out=$OUT_DIR/$1
  local last=$out/checkpoints/last/pretrained_model
  local common=(--dataset.repo_id="$REPO_ID" --dataset.root="$DATASET_ROOT")
  if [[ -f $out/.done ]]; then
    echo "== $name: already finished ($last)"; return
  fi
  if [[ -f $last/train_config.json ]]; then
    echo "== $name: resuming from $last"
    "$TRAIN" --config_path="$last/train_config.json" --resume=true "${EXTRA[@]}"
  else
    rm -rf "$out"
    echo "== $name"
    if [[ -n $path ]]; then
      "$TRAIN" --config_path="$CONFIGS/$name.json" --policy.path="$path" "${common[@]}" --output_dir="$out" "${EXTRA[@]}"
    else
      "$TRAIN" --config_path="$CONFIGS/$name.json" "${common[@]}" --output_dir="$out" "${EXTRA[@]}"
    fi
  fi
  touch "$out/.done"
}

EXTRA=("$@")
run_stage stage1_action
run_stage stage2_fusion "$OUT_DIR/stage1_action/checkpoints/last/pretrained_model"
run_stage stage3_joint "$OUT_DIR/stage2_fusion/checkpoints/last/pretrained_model"
echo "final policy: $OUT_DIR/stage3_joint/checkpoints/last/pretrained_model"
