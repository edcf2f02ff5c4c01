"""Coverage vs training step of one lpaf run's checkpoint evaluations (eval_ckpt.sh outputs) -> one figure.

python examples/pusht3d_diag/plot_eval.py runs/pusht3d_diag/img/skip64/eval --na 2 --out fig.png
    [--label "this run"] [--baseline examples/docs/pusht3d_diagnosis/image_skip64.json --baseline-label "..."]

``--baseline``: the JSON this script printed for an earlier run, drawn beside it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from lerobot_lpaf.envs.pusht3d import initial_coverage


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("eval_dir")
    p.add_argument("--na", type=int, default=2)
    p.add_argument("--out", required=True)
    p.add_argument("--label", default="policy")
    p.add_argument("--baseline", default=None, help="JSON printed by this script for an earlier run")
    p.add_argument("--baseline-label", default="earlier run")
    args = p.parse_args()
    rows = []
    for d in sorted(Path(args.eval_dir).glob(f"*_na{args.na}")):
        eps = json.loads((d / "eval_info.json").read_text())["per_task"][0]["metrics"]["per_episode"]
        cov = np.array([0.95 if e["success"] else min(e["max_reward"] * 0.95, 0.95) for e in eps])
        start = np.array([initial_coverage(e["seed"]) for e in eps])
        rows.append((int(d.name.split("_")[0]), cov.mean(), cov.std() / np.sqrt(len(cov)), start.mean(),
                     int((cov > start + 0.05).sum()), len(cov)))  # fmt: skip
    steps, mean, se, start, pushed, n = map(np.array, zip(*rows, strict=True))
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.errorbar(steps, mean, yerr=se, fmt="o-", label=f"{args.label} (mean max coverage, +-1 s.e.)")
    if args.baseline:
        base = json.loads(Path(args.baseline).read_text())
        ax.errorbar([r["step"] for r in base], [r["coverage"] for r in base], yerr=[r["se"] for r in base],
                    fmt="s--", color="grey", alpha=0.8, label=f"{args.baseline_label} (+-1 s.e.)")  # fmt: skip
    ax.plot(steps, start, "k:", label="block untouched, same episodes")
    for s, m, k, total in zip(steps, mean, pushed, n, strict=True):
        ax.annotate(
            f"{k}/{total}", (s, m), textcoords="offset points", xytext=(0, 8), ha="center", fontsize=8
        )
    ax.set_xlabel("gradient steps (batch 32)")
    ax.set_ylabel("mean max goal coverage")
    ax.set_title("labels: episodes that raised coverage > 0.05 above the start", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)
    print(
        json.dumps(
            [
                dict(zip(("step", "coverage", "se", "untouched", "pushed", "n"), map(float, r), strict=True))
                for r in rows
            ]
        )
    )


if __name__ == "__main__":
    main()
