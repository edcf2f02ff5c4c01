"""Success of the same checkpoints evaluated under two versions of the code (issue 21: rectify's estimate with
and without the rescue), read from two sets of ``lpaf-reproduce`` run folders that share their checkpoints and
evaluation layouts: per part (orbit, random remounts, small moves, appearance, appearance + remounts), per policy
label, the old and new success per training seed and their across-seed means, with a 95% bootstrap interval of
the difference over the evaluation layouts (the layouts are shared by the seeds and, on the orbit, by the
azimuths: one draw resamples the layouts for every seed and azimuth at once). Usage::

    python examples/rectify_diag/compare_estimators.py --old runs/appearance_v3_seed{seed} \\
        --new runs/appearance_v4_seed{seed} --seeds 0,1,2 [--labels lpaf_rect,lpaf_rect_1cam]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from lerobot_lpaf.tools.evaluate.store import current_entries

PARTS = {  # part -> (store file, what the tables call it)
    "sweep": ("results.json", "orbit, mean over azimuths"),
    "remount": ("remounts.json", "random remounts"),
    "small_moves": ("remounts.json", "small moves"),
    "appearance": ("remounts.json", "appearance alone"),
    "appearance_remount": ("remounts.json", "appearance + remounts"),
}


def outcomes(run: Path, part: str, label: str) -> dict[tuple[float, int], float]:
    """(azimuth or 0, episode seed) -> success (0/1) of ``label``'s current checkpoint in ``part``."""
    store, _ = PARTS[part]
    entries = current_entries(json.loads((run / part / store).read_text())["entries"])
    out = {}
    for e in entries:
        if e["label"] != label:
            continue
        az = float(e["azimuth_deg"]) if part == "sweep" else 0.0
        for seed, ok in zip(e["seeds"], e["successes"], strict=True):
            out[az, int(seed)] = float(ok)
    return out


def table(old: str, new: str, seeds: list[int], labels: list[str], draws: int) -> str:
    rng = np.random.default_rng(0)
    lines = [
        "| part | policy | old: mean (per seed) | new: mean (per seed) | new - old [95% CI] |",
        "|---|---|---|---|---|",
    ]
    for part, (_, title) in PARTS.items():
        for label in labels:
            per = []
            for s in seeds:
                a = outcomes(Path(old.format(seed=s)), part, label)
                b = outcomes(Path(new.format(seed=s)), part, label)
                if set(a) != set(b):
                    raise SystemExit(f"seed {s} {part} {label}: the two runs have different episodes")
                per.append((a, b))
            keys = sorted(per[0][0])
            layouts = sorted({k[1] for k in keys})
            old_m = np.array([[p[0][k] for k in keys] for p in per])  # (seeds, episodes)
            new_m = np.array([[p[1][k] for k in keys] for p in per])
            col = {lay: [i for i, k in enumerate(keys) if k[1] == lay] for lay in layouts}
            diffs = []
            for _ in range(draws):
                pick = rng.choice(len(layouts), len(layouts))
                idx = np.concatenate([col[layouts[j]] for j in pick])
                diffs.append(new_m[:, idx].mean() - old_m[:, idx].mean())
            lo, hi = np.percentile(diffs, [2.5, 97.5]) * 100
            fmt = lambda m: f"{m.mean() * 100:.1f} ({' / '.join(f'{v * 100:.0f}' for v in m.mean(1))})"  # noqa: E731
            lines.append(
                f"| {title} | {label} | {fmt(old_m)} | {fmt(new_m)} | "
                f"{(new_m.mean() - old_m.mean()) * 100:+.1f} [{lo:+.1f}, {hi:+.1f}] |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", required=True, help="run folder, {seed} for the training seed")
    parser.add_argument("--new", required=True, help="run folder, {seed} for the training seed")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--labels", default="lpaf_rect,lpaf_rect_1cam")
    parser.add_argument("--draws", type=int, default=2000, help="bootstrap draws")
    args = parser.parse_args()
    print("command:", " ".join(["python", *sys.argv]))
    seeds = [int(s) for s in args.seeds.split(",")]
    print(table(args.old, args.new, seeds, args.labels.split(","), args.draws))


if __name__ == "__main__":
    main()
