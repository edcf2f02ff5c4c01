"""The project's targets, checked seed by seed on a combined summary (tools/experiments/targets.py)."""

from __future__ import annotations

from lerobot_lpaf.tools.experiments.combined_report import headline_markdown, results_markdown
from lerobot_lpaf.tools.experiments.targets import check_targets


def _entry(sweep: float, remount: float) -> dict:
    return {
        "mean_success": sweep,
        "ci95": [sweep, sweep],
        "remount": {"mean_success": remount, "ci95": [0, 1]},
    }


def _combined(per_seed: dict[str, dict[str, dict]]) -> dict:
    return {"task": "buttons3d", "seeds": [int(s) for s in per_seed], "per_seed": per_seed}


def _row(rows: list[dict], text: str) -> dict:
    return next(r for r in rows if r["target"] == text)


def test_a_target_is_missed_when_one_seed_misses_it_and_met_only_at_three_seeds():
    """lpaf_rect >= 80% on remounts: 81 / 79 / 90 is missed (seed 1); 81 / 85 is 'met so far' (two seeds); 81 /
    85 / 90 is met. A relative target compares with the other policy at the same seed."""
    ok = {"lpaf_rect": _entry(0.97, 0.81), "reference_aug": _entry(0.60, 0.70)}
    low = {"lpaf_rect": _entry(0.97, 0.79), "reference_aug": _entry(0.60, 0.70)}
    high = {"lpaf_rect": _entry(0.97, 0.90), "reference_aug": _entry(0.60, 0.85)}
    remount80 = "lpaf_rect >= 80% (random remounts)"
    vs_aug = "lpaf_rect >= reference_aug + 10 points (random remounts)"

    rows = check_targets(_combined({"0": ok, "1": low, "2": high}))
    assert _row(rows, remount80)["verdict"] == "missed"
    assert [_row(rows, remount80)["per_seed"][s]["met"] for s in "012"] == [True, False, True]
    # 81 vs 70 + 10 met; 79 vs 80 missed; 90 vs 95 missed
    assert [_row(rows, vs_aug)["per_seed"][s]["needed"] for s in "012"] == [80.0, 80.0, 95.0]
    assert _row(rows, vs_aug)["verdict"] == "missed"
    assert _row(check_targets(_combined({"0": ok, "1": ok})), remount80)["verdict"] == "met so far"
    assert _row(check_targets(_combined({"0": ok, "1": ok, "2": high})), remount80)["verdict"] == "met"
    # a policy that was not evaluated: its targets are not measured, not met
    assert _row(rows, "lpaf_rect >= mixing_aug + 10 points (orbit mean)")["verdict"] == "not measured"


def test_the_one_camera_gain_share_and_the_reports_name_missed_targets():
    """lpaf_rect_1cam keeps >= 80% of lpaf_rect's gain over reference: 40 -> 90 (rect) needs 80 for 1cam; 78
    misses it, and both reports say so."""
    seed = {
        "reference": _entry(0.40, 0.40),
        "lpaf_rect": _entry(0.90, 0.90),
        "lpaf_rect_1cam": _entry(0.78, 0.85),
    }
    combined = _combined({"0": seed})
    rows = check_targets(combined)
    orbit = _row(rows, "lpaf_rect_1cam's gain over reference >= 80% of lpaf_rect's (orbit mean)")
    assert orbit["per_seed"]["0"] == {
        "values": {"lpaf_rect_1cam": 78.0, "reference": 40.0, "lpaf_rect": 90.0},
        "needed": 80.0,
        "met": False,
    }
    remount = _row(rows, "lpaf_rect_1cam's gain over reference >= 80% of lpaf_rect's (random remounts)")
    assert remount["verdict"] == "met so far"
    # the report functions read only what the tables need: give them the rest empty
    full = {
        **combined,
        "budget": "full",
        "budget_settings": {},
        "bootstrap": {"scheme": "x", "n_resamples": 1, "rng_seed": 0},
        "code": {},
        "incomplete": {},
        "across_seeds": {},
        "differences": {},
        "per_azimuth": {},
        "sources": {"0": "s"},
        "commands": {"0": "c"},
        "missing_parts": {"0": []},
    }
    assert (
        "| lpaf_rect_1cam's gain over reference >= 80% of lpaf_rect's (orbit mean) | 22 | **missed**: 78.0 vs 80.0 | missed |"
        in results_markdown(full)
    )
    missed = "lpaf_rect >= 95% (orbit mean); lpaf_rect_1cam's gain over reference >= 80% of lpaf_rect's (orbit mean)"
    assert f"Targets missed: {missed}." in headline_markdown(full)


def test_metaworld_targets_read_the_reference_view_from_the_orbit_rows():
    """metaworld_mv's targets (issue 25): the reference policy >= 60% at the reference view and lpaf_rect no worse
    than it by more than 2 points there, both read from the sweep's azimuth-0 row of each seed (not the orbit
    mean), and lpaf_rect >= mixing + 10 on remounts."""

    def rows_at(zero: dict[str, float]) -> list[dict]:
        return [
            {"azimuth_deg": -45.0, "per_seed": {"0": 0.1}},
            {"azimuth_deg": 0.0, "per_seed": zero},
        ]

    per_seed = {
        "0": {
            "reference": _entry(0.40, 0.30),  # orbit mean 40%, 94% at azimuth 0
            "mixing": _entry(0.60, 0.50),
            "lpaf_rect": _entry(0.80, 0.65),
        }
    }
    combined = {
        "task": "metaworld_mv",
        "seeds": [0],
        "per_seed": per_seed,
        "per_azimuth": {"reference": rows_at({"0": 0.94}), "lpaf_rect": rows_at({"0": 0.91}), "mixing": []},
    }
    rows = check_targets(combined)
    learns = _row(rows, "reference >= 60% (reference view)")["per_seed"]["0"]
    assert learns == {"values": {"reference": 94.0}, "needed": 60.0, "met": True}
    same = _row(rows, "lpaf_rect >= reference - 2 points (reference view)")["per_seed"]["0"]
    assert same["needed"] == 92.0 and not same["met"]
    remount = _row(rows, "lpaf_rect >= mixing + 10 points (random remounts)")["per_seed"]["0"]
    assert remount["needed"] == 60.0 and remount["met"]
