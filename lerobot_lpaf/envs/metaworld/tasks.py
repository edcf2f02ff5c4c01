"""MetaWorld v3 tasks for ``metaworld_mv``: names, instructions, and the task env built without
``metaworld.MT1`` through a subclass that fixes ``reset_mocap_welds`` for MuJoCo >= 3.17.

Why (measured in examples/docs/metaworld_feasibility.md): metaworld 3.0.0's ``reset_mocap_welds`` writes 11
values into each weld's ``model.eq_data`` row, which has ``mjNEQDATA`` = 12 entries from MuJoCo 3.17 on, so every
task env fails in its constructor. The subclass built here writes the first 11 entries only (what metaworld
3.1.2 does; the 12th keeps its compiled value). ``metaworld.MT1`` instantiates the unmodified class to draw its
goals, so the task is set up as MT1's tasks would set it, on the subclass: fully observable (the goal is in the
39-dim observation, as the scripted policies need it) and with positions drawn at each reset from the env's
own generator (``env.seed(episode_seed)``). Nothing in metaworld is changed: only instances of the subclasses
carry the override.

Only the instructions are read without metaworld (from LeRobot's ``metaworld_config.json``, the prompts of
LeRobot's MetaWorld datasets), so configs validate ``--env.task`` at parse time.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from typing import Any

import numpy as np

# The 11 weld parameters metaworld writes (anchor 0 0 0, relative pose 0 0 0 / quat -1 0 0 0, torquescale 5).
WELD_DATA = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 5.0])
# The metaworld release the task set-up below was written and tested against (its private attributes).
SUPPORTED_METAWORLD = "3.0.0"
INSTALL_HINT = (
    "install the project's metaworld extra: pip install -e '.[metaworld]' in a checkout, or "
    "pip install 'lerobot_policy_lpaf[metaworld]' (it pins metaworld==3.0.0)"
)


@functools.cache
def task_instructions() -> dict[str, str]:
    """Task name (e.g. ``push-v3``) -> its instruction (``Push the puck to a goal``): LeRobot's
    ``TASK_DESCRIPTIONS`` for MetaWorld, read from its json file (no metaworld import). 50 tasks."""
    path = resources.files("lerobot.sim.integrations") / "metaworld_config.json"
    with path.open() as f:
        return dict(json.load(f)["TASK_DESCRIPTIONS"])


# Joins the tasks of one multi-task env (``--env.task=drawer-open-v3+plate-slide-v3``). Not a comma: LeRobot's
# make_env splits ``--env.task`` at commas into suites evaluated one by one, which a gym env does not have.
TASK_SEPARATOR = "+"


def check_task(label: str, task: object) -> str:
    """Validate a MetaWorld v3 task name, or several distinct ones joined by ``+`` (a multi-task env: episode
    seed ``s`` runs task ``s % n`` of them, :func:`episode_task`); returns it with spaces removed. The message
    names ``label``, a few valid names and the value found."""
    known = task_instructions()
    names = [t.strip() for t in task_list(task)] if isinstance(task, str) else []
    bad = [t for t in names if t not in known]
    if not names or bad:
        hint = ""
        if any("," in t for t in bad):
            hint = (
                f" (join the tasks of one multi-task env with {TASK_SEPARATOR!r}, e.g. drawer-open-v3+plate-slide-v3:"
                " LeRobot's make_env splits --env.task at commas into separate suites, which this env does not have)"
            )
        elif any(t.startswith("metaworld-") for t in bad):
            hint = (
                " (without LeRobot's 'metaworld-' prefix: "
                + ", ".join(t.removeprefix("metaworld-") for t in bad)
                + ")"
            )
        elif len(names) > 1:
            hint = f" (not tasks: {', '.join(map(repr, bad))})"
        raise ValueError(
            f"{label} must be a MetaWorld v3 task such as push-v3, reach-v3, pick-place-v3 or door-open-v3, or "
            f"several joined by {TASK_SEPARATOR!r} ({len(known)} tasks: {', '.join(sorted(known))}), found "
            f"{task!r}{hint}"
        )
    if len(set(names)) != len(names):
        raise ValueError(f"{label}: a task is named twice in {task!r}; name each task once")
    return TASK_SEPARATOR.join(names)


def task_list(task: str) -> list[str]:
    """The tasks of a checked ``task`` value (one name, or several joined by ``+``), in order."""
    return task.split(TASK_SEPARATOR)


def episode_task(tasks: list[str], episode_seed: int) -> str:
    """The task episode ``episode_seed`` runs in a multi-task env: ``tasks[episode_seed % len(tasks)]``, so
    consecutive seeds (lpaf-record's attempts, lerobot-eval's episodes) cycle through the tasks evenly."""
    return tasks[episode_seed % len(tasks)]


def require_metaworld() -> Any:
    """Import and return ``metaworld``, or raise ModuleNotFoundError saying how to install it."""
    try:
        import metaworld
        import metaworld.policies  # noqa: F401
    except ModuleNotFoundError as err:
        raise ModuleNotFoundError(
            f"the metaworld_mv env needs the 'metaworld' package, which is not installed ({err}); {INSTALL_HINT}"
        ) from err
    return metaworld


def _reset_mocap_welds(self: Any) -> None:
    """metaworld's ``reset_mocap_welds`` for any ``mjNEQDATA`` >= 11: the first 11 entries of each weld row."""
    from lerobot_lpaf.envs._gl import mujoco

    if self.model.nmocap > 0 and self.model.eq_data is not None:
        for i in range(self.model.neq):
            if self.model.eq_type[i] == mujoco.mjtEq.mjEQ_WELD:
                self.model.eq_data[i, : WELD_DATA.size] = WELD_DATA


@functools.cache
def weld_fixed_class(task: str) -> type:
    """The task's metaworld env class, subclassed with the ``reset_mocap_welds`` above (one class per task,
    created once)."""
    require_metaworld()
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    if task not in ALL_V3_ENVIRONMENTS:
        raise ValueError(
            f"metaworld has no task {task!r} (its v3 tasks: {', '.join(sorted(ALL_V3_ENVIRONMENTS))})"
        )
    cls = ALL_V3_ENVIRONMENTS[task]
    return type(cls.__name__ + "WeldFix", (cls,), {"reset_mocap_welds": _reset_mocap_welds})


def build_task_env(task: str) -> Any:
    """A metaworld task env of ``task`` (no renderer of its own), ready for ``seed(s)`` + ``reset()``.

    Set up as ``metaworld.MT1`` + ``set_task`` would, without MT1: fully observable (the goal in the last 3
    entries of the 39-dim observation), positions drawn at each reset from the env's generator. The cached
    observation space (built while the goal was hidden, with goal bounds 0) is dropped, as ``set_task`` does:
    kept, ``step()`` clips the goal to 0 and every scripted policy fails."""
    env = weld_fixed_class(task)()
    missing = [
        name
        for name in ("_partially_observable", "_set_task_called", "_freeze_rand_vec", "seeded_rand_vec")
        if not hasattr(env, name)
    ]
    if missing:
        from importlib.metadata import version

        raise RuntimeError(
            f"metaworld {version('metaworld')} lacks {missing}, which the metaworld_mv env sets up; expected "
            f"metaworld=={SUPPORTED_METAWORLD} ({INSTALL_HINT})"
        )
    env._partially_observable = False
    env.__dict__.pop("sawyer_observation_space", None)
    env._set_task_called = True
    env._freeze_rand_vec = False
    env.seeded_rand_vec = True
    env._set_task_inner()
    return env
