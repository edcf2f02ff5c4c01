"""The shipped stage-1 configs (configs/<sim>/stage1_action.json) name only real lpaf fields, with allowed values,
and pusht3d's carries its recipe (examples/docs/pusht3d_diagnosis.md, sections 9 and 12)."""

import json
from pathlib import Path

import pytest

from lerobot_lpaf.policy.configuration_lpaf import LpafConfig

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.parametrize(
    "sim", sorted(p.name for p in CONFIGS.iterdir() if (p / "stage1_action.json").exists())
)
def test_stage1_config_builds_an_lpaf_config(sim):
    block = json.loads((CONFIGS / sim / "stage1_action.json").read_text())["policy"]
    assert block.pop("type") == "lpaf"
    config = LpafConfig(**block)  # an unknown field is a TypeError, a bad value a ValueError
    assert config.training_stage == "action"


def test_pusht3d_stage1_carries_the_recipe():
    cfg = json.loads((CONFIGS / "pusht3d" / "stage1_action.json").read_text())
    assert cfg["policy"]["action_state_skip"] is True and cfg["policy"]["n_action_steps"] == 2
    assert cfg["policy"]["action_head"] == "flow"  # section 12: the L1 head averages the expert's modes
    assert (cfg["steps"], cfg["batch_size"], cfg["save_freq"]) == (25000, 32, 2500)
    assert "device" not in cfg["policy"]  # no pinned device in a shipped config
