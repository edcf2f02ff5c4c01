"""Every choice a console tool accepts is named in its ``--help`` with a line that says what it is, read from the
registries the tool itself uses (so a new plan, part, task... is listed, or this fails, without editing here)."""

from __future__ import annotations

import re

import pytest


def _flat(text: str) -> str:
    return " ".join(text.split())


def _listed(help_text: str, name: str, about: str) -> None:
    """``name`` has a line of ``help_text`` of its own that starts with it and goes on with ``about``."""
    assert about.strip(), f"{name!r} has no description in its registry: give it one where it is defined"
    assert re.search(rf"^\s*{re.escape(name)}\s", help_text, re.M), f"{name!r} starts no line of --help"
    assert f"{name} {_flat(about)}" in _flat(help_text), f"{name!r} is not listed with {about!r} in --help"


def _option(help_text: str, option: str, about: str) -> None:
    """An option listed with its metavar and its help."""
    assert about.strip(), f"{option} has no help in its registry"
    assert re.search(rf"{re.escape(option)} \S+ {re.escape(_flat(about))}", _flat(help_text)), option


@pytest.fixture
def wide(monkeypatch):
    """argparse wraps option help at the terminal width (and at hyphens): one line per option here."""
    monkeypatch.setenv("COLUMNS", "1000")


@pytest.fixture
def reproduce_help(wide, capsys) -> str:
    from lerobot_lpaf.tools.experiments import reproduce

    with pytest.raises(SystemExit) as done:
        reproduce.parse_args(["--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


def test_reproduce_help_lists_every_part(reproduce_help):
    from lerobot_lpaf.tools.experiments import reproduce
    from lerobot_lpaf.tools.experiments.plan import MOVE_SETS

    assert reproduce.PARTS and set(MOVE_SETS) <= set(reproduce.PARTS)  # each move set runs as a part
    for name, about in reproduce.PARTS.items():
        _listed(reproduce_help, name, about)


def test_reproduce_help_lists_every_policy_control_oracle_and_ablation(reproduce_help):
    from lerobot_lpaf.tools.experiments.plan import (
        ABLATIONS,
        BUDGETS,
        ORACLES,
        POLICY_KINDS,
        describe_policies,
        plan_runs,
    )

    every = describe_policies(True)
    # what --policies accepts (with every ablation planned) is what is described
    assert list(every) == list(plan_runs(BUDGETS["smoke"], True)[1])
    assert {"lpaf_rect", "lpaf_rect_oracle", "none_ft", "mixing_cont"} <= set(every)
    assert set(ORACLES) <= set(every)
    for label, info in every.items():
        assert info.kind in POLICY_KINDS, (label, info.kind)
        _listed(reproduce_help, label, info.about)
    for name, about in ABLATIONS.items():
        _listed(reproduce_help, name, about)
        added = [label for label in describe_policies({name}) if label not in describe_policies()]
        assert added, f"the ablation {name!r} adds no policy"
        assert f"{name} {_flat(about)}; adds {', '.join(added)}" in _flat(reproduce_help)


def test_reproduce_help_lists_every_base_plan_and_its_policies(reproduce_help):
    from lerobot_lpaf.tools.experiments.plan import (
        ADAPTER_BASES,
        BUDGETS,
        describe_adapter_policies,
        plan_adapter_runs,
    )

    assert ADAPTER_BASES
    for base, about in ADAPTER_BASES.items():
        _listed(reproduce_help, base, about)
        policies = describe_adapter_policies(base)
        assert list(policies) == list(plan_adapter_runs(BUDGETS["smoke"], base, 1e-3)[1])
        for label, info in policies.items():
            _listed(reproduce_help, label, info.about)


def test_reproduce_help_names_every_task_budget_and_stale_choice(reproduce_help):
    from lerobot_lpaf.envs.configs import TASKS
    from lerobot_lpaf.tools.experiments.parts import STALE_CHOICES
    from lerobot_lpaf.tools.experiments.plan import BUDGET_ABOUT, BUDGETS

    assert set(BUDGET_ABOUT) == set(BUDGETS)
    text = _flat(reproduce_help)
    for registry in (TASKS, BUDGET_ABOUT, STALE_CHOICES):
        for name, about in registry.items():
            assert about.strip(), name
            assert f"{name}: {_flat(about)}" in text, name


def test_tasks_are_the_registered_lpaf_env_types():
    from lerobot.envs.configs import EnvConfig

    from lerobot_lpaf.envs.configs import TASKS, TableTopEnvConfig

    assert list(TASKS) == [
        n for n, c in EnvConfig.get_known_choices().items() if issubclass(c, TableTopEnvConfig)
    ]
    assert {"pusht3d", "buttons3d"} <= set(TASKS) and all(TASKS.values())


def test_sweep_help_lists_every_grid_dimension_remount_range_and_task(wide):
    from lerobot_lpaf.envs.configs import TASKS
    from lerobot_lpaf.tools.evaluate import sweep
    from lerobot_lpaf.tools.evaluate.grid import GRID_DIMENSIONS
    from lerobot_lpaf.tools.evaluate.remount import REMOUNT_OPTIONS, TARGET_OFFSET_HELP

    text = sweep.build_parser().format_help()
    for spec in GRID_DIMENSIONS.values():
        _option(text, spec.option, spec.help)
    for name, spec in REMOUNT_OPTIONS.items():
        _option(text, f"--remount.{name}", spec.help)
    _option(text, "--remount.target_offset", TARGET_OFFSET_HELP)
    for name, about in TASKS.items():
        _listed(text, name, about)


def test_record_help_lists_every_task(wide):
    from lerobot_lpaf.tools.record.args import TASK_OPTIONS, build_parser, option_tasks
    from lerobot_lpaf.tools.record.settings import record_tasks

    text = build_parser().format_help()
    assert list(record_tasks()) == ["pusht3d", "buttons3d", "metaworld_mv"]
    for name, about in record_tasks().items():
        _listed(text, name, about)
    # Which tasks take each task-specific option (derived from the env configs' fields).
    assert option_tasks("--landmark / --no-landmark") == ["pusht3d", "buttons3d"]
    assert option_tasks("--target-color") == ["buttons3d"]
    assert option_tasks("--metaworld-task") == ["metaworld_mv"]
    for option in TASK_OPTIONS:
        _listed(text, option, ", ".join(option_tasks(option)))
