#!/usr/bin/env bash
# usage: eval_ckpt.sh <run dir> <step, e.g. 001000> <n_action_steps> [episodes] [tag extra lerobot-eval flags...]
# e.g. eval_ckpt.sh runs/x 025000 2 100 fs5 --policy.flow_steps=5 (written to <run>/eval/<step>_na<n>_<tag>)
RUN=$1; STEP=$2; NA=$3; N=${4:-20}; TAG=${5:+_$5}; EXTRA=("${@:6}")
cd "$(dirname "$0")/../.."
export PYTHONPATH=$PWD MUJOCO_GL=egl HF_HUB_OFFLINE=1 OMP_NUM_THREADS=1
OUT=$RUN/eval/${STEP}_na${NA}${TAG}
rm -rf $OUT; mkdir -p $RUN/eval
taskset -c 1 ${VENV_BIN:-/work/main/.venv/bin}/lerobot-eval --policy.path=$RUN/checkpoints/$STEP/pretrained_model \
  --policy.n_action_steps=$NA --policy.device=cpu --env.type=pusht3d --env.image_size=64 \
  --eval.n_episodes=$N --eval.batch_size=10 --eval.use_async_envs=false --env.render_size=64 --seed=900000 "${EXTRA[@]}" --output_dir=$OUT > $OUT.log 2>&1
${VENV_BIN:-/work/main/.venv/bin}/python - "$OUT" <<'PY'
import json, sys, pathlib
info = json.loads(next(pathlib.Path(sys.argv[1]).rglob("eval_info.json")).read_text())
eps = info["per_task"][0]["metrics"]["per_episode"]
cov = [min(e["max_reward"] * 0.95, 0.95) if not e["success"] else 0.95 for e in eps]
print(json.dumps({"dir": sys.argv[1], "n": len(eps), "success": sum(e["success"] for e in eps) / len(eps),
                  "mean_max_coverage": sum(cov) / len(cov), "seeds": [eps[0].get("seed"), eps[-1].get("seed")]}))
PY
