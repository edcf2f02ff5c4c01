"""Success per task of a multi-task env (tools/experiments/per_task.py): episode seed s ran task s % n, split out
of one folder's stores, shown in its results.md and averaged over training seeds."""

from __future__ import annotations

import json

from lerobot_lpaf.tools.experiments.per_task import (
    combine_per_task,
    combined_markdown,
    per_task_markdown,
    per_task_success,
)

TASKS = ["drawer-open-v3", "plate-slide-v3"]


def _entry(label: str, seeds: list[int], successes: list[bool], azimuth: float = 0.0) -> dict:
    return {"label": label, "azimuth_deg": azimuth, "seeds": seeds, "successes": successes}


def test_outcomes_split_by_seed_mod_n_per_part_and_seed():
    """Even seeds are the drawer, odd ones the plate: the reference view is the azimuth-0 cell only, the orbit
    every cell, the remounts their own entries; the across-seed mean averages the seeds' per-task rates."""
    sweep = [
        _entry("ref", [10, 11, 12, 13], [True, False, True, False]),  # drawer 2/2, plate 0/2 at azimuth 0
        _entry("ref", [10, 11, 12, 13], [False, False, False, True], azimuth=45.0),
    ]
    remount = [_entry("ref", [20, 21], [False, True])]
    got = per_task_success(sweep, {"remount": remount, "small_moves": None}, TASKS)
    assert set(got) == {"reference_view", "sweep", "remount"}  # small_moves did not run: no such metric
    assert got["reference_view"]["ref"]["drawer-open-v3"] == {"n": 2, "n_success": 2, "success": 1.0}
    assert got["reference_view"]["ref"]["plate-slide-v3"]["success"] == 0.0
    assert got["sweep"]["ref"]["drawer-open-v3"] == {"n": 4, "n_success": 2, "success": 0.5}
    assert got["sweep"]["ref"]["plate-slide-v3"] == {"n": 4, "n_success": 1, "success": 0.25}
    assert got["remount"]["ref"]["plate-slide-v3"]["success"] == 1.0
    md = "\n".join(per_task_markdown(got, TASKS, ["ref"]))
    assert (
        "| ref | reference view | 100% (2) | 0% (2) |" in md and "| ref | orbit | 50% (4) | 25% (4) |" in md
    )

    other = json.loads(json.dumps(got))
    other["sweep"]["ref"]["drawer-open-v3"]["success"] = 1.0
    combined = combine_per_task([{"seed": 0, "per_task": got}, {"seed": 1, "per_task": other}, {"seed": 2}])
    drawer = combined["sweep"]["ref"]["drawer-open-v3"]
    assert drawer == {"per_seed": {"0": 0.5, "1": 1.0}, "mean_success": 0.75}
    md = "\n".join(
        combined_markdown({"per_task": combined, "metaworld_tasks": TASKS, "policies": {"ref": "r"}})
    )
    assert "| ref | orbit | 75% (50, 100) | 25% (25, 25) |" in md
    assert combine_per_task([{"seed": 0}]) is None and combined_markdown({"policies": {}}) == []
