"""Print the orbit sweep's successes per policy and azimuth of lpaf-reproduce folders, read from each folder's
``sweep/results.json`` store (finished or in progress: the cells evaluated so far), one row per policy and seed.

    python examples/metaworld_diag/orbit_table.py runs/mw_seed0 runs/mw_seed1
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument(
        "folders", nargs="+", type=Path, help="lpaf-reproduce output folders (one per training seed)"
    )
    args = p.parse_args()
    rows: dict[str, dict[str, dict[float, tuple[int, int]]]] = {}
    azimuths: set[float] = set()
    for folder in args.folders:
        for e in json.loads((folder / "sweep" / "results.json").read_text())["entries"]:
            rows.setdefault(e["label"], {}).setdefault(folder.name, {})[e["azimuth_deg"]] = (
                e["n_success"],
                e["n_episodes"],
            )
            azimuths.add(e["azimuth_deg"])
    order = sorted(azimuths)
    print("| policy | folder | " + " | ".join(f"{a:+g}" for a in order) + " | mean |")
    print("|---" * (len(order) + 3) + "|")
    for label, by_folder in rows.items():
        for name, cells in by_folder.items():
            shown = [f"{cells[a][0]}/{cells[a][1]}" if a in cells else "-" for a in order]
            k, n = sum(c[0] for c in cells.values()), sum(c[1] for c in cells.values())
            print(f"| {label} | {name} | " + " | ".join(shown) + f" | {100 * k / n:.0f}% |")


if __name__ == "__main__":
    main()
