"""Coverage vs training step of the state-only runs (train_state.py metrics.json files) -> one figure.

python examples/pusht3d_diag/plot_state.py examples/docs/pusht3d_diagnosis/state/*.json --out fig.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("metrics", nargs="+")
    p.add_argument("--out", required=True)
    p.add_argument(
        "--floor", type=float, default=0.045, help="coverage of an untouched block (seeds 900000-900049)"
    )
    args = p.parse_args()
    fig, ax = plt.subplots(figsize=(6, 4))
    for path in args.metrics:
        m = json.loads(Path(path).read_text())
        ev = m["eval"]
        label = f"{Path(path).stem} ({m['episodes']} demos)"
        ax.plot([e["step"] for e in ev], [e["mean_max_coverage"] for e in ev], "o-", label=label)
    ax.axhline(args.floor, color="k", ls=":", lw=0.8, label="block untouched")
    ax.set_xlabel("gradient steps (batch 256)")
    ax.set_ylabel("mean max goal coverage (50 episodes)")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=90)


if __name__ == "__main__":
    main()
