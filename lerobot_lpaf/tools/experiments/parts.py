"""The parts of ``lpaf-reproduce``'s experiment, each an idempotent step through a console script.

:func:`record` (``lpaf-record``), :func:`train` (``lerobot-train``), :func:`offline` (``lpaf-offline-error``),
:func:`heatmaps` (``lpaf-heatmap``), :func:`sweep` and :func:`moves` (``lpaf-sweep``) each skip what a finished
earlier run left (a marker file ``LPAF_DONE.json`` with the settings and code state, checked by
:func:`finished`), run the tool with :func:`run_cmd` (its output teed to ``logs/``) and time themselves with a
:class:`Timer`. What they run comes from :mod:`.experiment_plan`. Instead of :func:`record`,
:func:`shared_data` (``--data-from``) takes the finished recordings of another output folder, read-only.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from lerobot_lpaf.tools.common.io import atomic_write_json
from lerobot_lpaf.tools.experiments import provenance
from lerobot_lpaf.tools.experiments.plan import (
    APPEARANCE_MOVES,
    APPEARANCE_SET,
    CONFIGS_DIR,
    ORACLES,
    Budget,
    Run,
    first_episode_seed,
    move_set,
    sweep_azimuths,
    task_recipe,
)
from lerobot_lpaf.tools.record.settings import aux_stream_key

# The parts of the experiment (``--parts``), in the order they run -> what each does, for ``--help``. A move
# set of ``MOVE_SETS`` is a part of the same name.
PARTS = {
    "record": "the multiview training dataset (reference 0 deg, auxiliary +-45 / +-90 deg, wrist) and a held-out "
    "probe dataset seen from every sweep azimuth (lpaf-record)",
    "train": "every policy through the real lerobot-train with the stage configs in configs/<task>/ (same "
    "encoder and the same total number of gradient steps for every policy)",
    "offline": "the paired-view offline action error per azimuth (lpaf-offline-error)",
    "heatmap": "latent-similarity heatmaps of the fusion policies on a held-out frame (lpaf-heatmap)",
    "sweep": "closed-loop success per azimuth with lerobot-eval's rollout code (lpaf-sweep)",
    "remount": "closed-loop success at random remounts: each episode's camera at a pose drawn from wide ranges "
    "of azimuth, elevation, distance, field of view, look-at offset and roll, the same poses for every policy "
    "(lpaf-sweep --remount.*)",
    "small_moves": "closed-loop success with the reference camera nudged (azimuth, elevation, distance drawn "
    "per episode from small ranges), the same poses for every policy (lpaf-sweep --remount.*)",
    "appearance": "closed-loop success with the camera at the reference pose and the scene's look drawn per "
    "episode (light intensity, colour and direction, table/floor/wall colours, distractors: APPEARANCE_SET), the "
    "same looks for every policy (lpaf-sweep --remount.n --appearance)",
    "appearance_remount": "closed-loop success with each episode at a random remount and a random look, the "
    "same draws for every policy (lpaf-sweep --remount.* --appearance)",
    "report": "summary.json and results.md (tables, ablations) from the outputs above",
}
DONE = "LPAF_DONE.json"
# ``<output>/data/SHARED_DATA``: the folder whose recordings this one uses (``--data-from``) and their markers.
SHARED_DATA = "LPAF_SHARED_DATA.json"
RECORDINGS = ("train", "probe")  # the datasets under ``<output>/data/``


def bin_script(name: str) -> str:
    """A console script of the running environment (lerobot-train, lpaf-record...)."""
    path = Path(sys.executable).parent / name
    if not path.exists():
        raise FileNotFoundError(f"{name} not found next to {sys.executable}: install lerobot_policy_lpaf")
    return str(path)


def run_cmd(cmd: list[str], log: Path) -> None:
    """Run a command, teeing its output to ``log``; raise with the log's tail when it fails."""
    log.parent.mkdir(parents=True, exist_ok=True)
    print("$ " + " ".join(cmd), flush=True)
    with log.open("a") as f:
        f.write("$ " + " ".join(cmd) + "\n")
        f.flush()
        proc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT)
    if proc.returncode != 0:
        tail = "\n".join(log.read_text().splitlines()[-25:])
        raise RuntimeError(f"command failed (exit {proc.returncode}), log {log}:\n{tail}")


class Timer:
    """Wall time per part, kept in ``timings.json`` across re-runs.

    Each write re-reads the file and merges this process's parts into it, so that two invocations on one
    output folder (e.g. ``--ablations --parts train`` while the main sweep runs) keep each other's entries.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.own: dict[str, float] = {}

    @property
    def data(self) -> dict[str, float]:
        return json.loads(self.path.read_text()) if self.path.exists() else {}

    def __call__(self, part: str, seconds: float) -> None:
        data = self.data
        if part not in self.own:  # a part timed by an earlier run of the command accumulates
            self.own[part] = data.get(part, 0.0)
        self.own[part] = round(self.own[part] + seconds, 1)
        atomic_write_json(self.path, {**data, **self.own})
        print(f"[{part}] {seconds:.0f}s", flush=True)


# --stale: what to do with a finished part whose recorded settings or code differ from now -> what it does.
STALE_CHOICES = {
    "refuse": "stop and say why",
    "rerun": "redo it and what starts from it",
    "reuse": "keep it, with a warning",
}
EVAL_BATCH = 10  # envs stepped together in the sweeps (episode i still runs with seed start + i)


def finished(marker: Path, part: str, settings: dict, stale: str) -> bool:
    """Whether the part whose marker file is ``marker`` is done and may be reused with ``settings`` now.

    A marker whose recorded settings or code fingerprint differ (:func:`provenance.stale_reasons`) is handled by
    ``stale``: ``refuse`` stops with the reasons, ``rerun`` returns False (the caller redoes the part),
    ``reuse`` keeps it with a warning."""
    if not marker.exists():
        return False
    reasons = provenance.stale_reasons(json.loads(marker.read_text()), part, settings)
    if not reasons:
        return True
    where = marker.parent
    if stale == "reuse":
        print(f"warning: reusing {where} although " + "; ".join(reasons), flush=True)
        return True
    if stale == "rerun":
        print(f"re-running {where}: " + "; ".join(reasons), flush=True)
        return False
    raise SystemExit(
        f"{where} was finished with other settings or code: "
        + "; ".join(reasons)
        + ". Pass --stale=rerun to "
        "redo it (and what depends on it), --stale=reuse to keep it anyway, or use another --output-dir."
    )


def record_plan(
    task: str,
    b: Budget,
    seed: int,
    landmark: bool | None = False,
    target_color: str | None = None,
    image_size: int | None = None,
) -> dict[str, dict]:
    """The recorded settings of the training dataset (``train``, seed ``seed``) and of the held-out probe
    dataset (``probe``, seed ``seed`` + 100000, seen from every sweep azimuth), as their markers hold them
    (``target_color``, ``image_size`` and the task's ``expert_options`` and ``metaworld_task``
    (:func:`.plan.task_recipe`) only when set, so that the folders recorded before them, at the recorder's
    defaults, stay current). ``landmark`` None: a task without the landmark (metaworld_mv)."""
    plan = {
        "train": {
            "task": task,
            "episodes": b.episodes,
            "seed": seed,
            "aux_azimuths": "-90,-45,45,90",
            "landmark": landmark,
        },
        "probe": {
            "task": task,
            "episodes": b.probe_episodes,
            "seed": seed + 100_000,
            "aux_azimuths": ",".join(str(a) for a in sweep_azimuths(b) if a != 0),
            "landmark": landmark,
        },
    }
    recipe = task_recipe(task)
    for key, value in (
        ("target_color", target_color),
        ("image_size", image_size),
        ("expert_options", dict(recipe.expert_options) or None),
        ("metaworld_task", recipe.metaworld_task),
    ):
        if value is not None:
            for settings in plan.values():
                settings[key] = value
    return plan


def record(
    task: str,
    b: Budget,
    out: Path,
    seed: int,
    timer: Timer,
    landmark: bool | None = True,
    stale: str = "refuse",
    target_color: str | None = None,
    image_size: int | None = None,
) -> tuple[Path, Path]:
    """The training and probe datasets (``lpaf-record``), on the scene with the landmark or (``landmark=False``)
    the symmetric table; the scene is passed to the recorder explicitly either way (``landmark`` None: a task
    without one, metaworld_mv, whose recipe's tasks are passed as ``--metaworld-task``). ``target_color``: buttons3d
    names that button in every episode (``lpaf-record --target-color``). ``image_size``: the side of every camera
    image (``lpaf-record --image-size``; None: the recorder's default, 96 px); the training reads it from the
    dataset, the evaluation parts need the same ``EvalScene.image_size``. An interrupted recording (a dataset
    without its marker) is resumed: its finished episodes stay and the recorder adds the missing ones, at the
    seeds an uninterrupted run would have used (``--append --until-episodes``); a stale one is recorded anew."""
    data, probe = out / "data" / "train", out / "data" / "probe"
    t0 = time.perf_counter()
    for name, settings in record_plan(task, b, seed, landmark, target_color, image_size).items():
        root, n, s, aux = (
            out / "data" / name,
            settings["episodes"],
            settings["seed"],
            settings["aux_azimuths"],
        )
        if finished(root / DONE, "record", settings, stale):
            continue
        # Interrupted with today's settings and code (lpaf-record also checks the settings): the missing
        # episodes, from its next seed; finished but stale, or interrupted under other code: anew.
        started = root.parent / f".{name}.started.json"
        resume = (
            root.exists()
            and any(root.iterdir())
            and not (root / DONE).exists()
            and started.exists()
            and not provenance.stale_reasons(json.loads(started.read_text()), "record", settings)
        )
        if root.exists() and not resume:
            shutil.rmtree(root)
        root.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(started, provenance.record_for("record", settings))
        run_cmd(
            [
                bin_script("lpaf-record"),
                f"--task={task}",
                f"--root={root}",
                f"--repo-id=local/{root.name}",
                f"--until-episodes={n}",
                *(["--append"] if resume else [f"--seed={s}"]),
                f"--aux-azimuths={aux}",
                *landmark_flags(landmark),
                *([f"--metaworld-task={settings['metaworld_task']}"] if "metaworld_task" in settings else []),
                *([f"--target-color={target_color}"] if target_color else []),
                *([f"--image-size={image_size}"] if image_size is not None else []),
                *(f"--expert-option={k}={v:g}" for k, v in settings.get("expert_options", {}).items()),
            ],
            out / "logs" / f"record_{root.name}.log",
        )
        atomic_write_json(root / DONE, provenance.record_for("record", settings))
    timer("record", time.perf_counter() - t0)
    return data, probe


def landmark_flags(landmark: bool | None) -> list[str]:
    """lpaf-record's scene flag: ``--landmark`` / ``--no-landmark``, none for a task without a landmark."""
    return [] if landmark is None else ["--landmark" if landmark else "--no-landmark"]


def legacy_record_marker(recorded: dict, root: Path) -> dict:
    """A recording marker of the first format (its settings at the top level, no task and no code state) in
    today's form: the task read from the dataset's own ``meta/lpaf_record.json``, the code state unrecorded (so
    it is stale for :func:`provenance.stale_reasons`). Other markers are returned unchanged."""
    if "settings" in recorded or "episodes" not in recorded:
        return recorded
    log = root / "meta" / "lpaf_record.json"
    task = json.loads(log.read_text())["settings"]["task"] if log.exists() else None
    return {"settings": {"task": task, **recorded}, "code": {"commit": "unrecorded"}, "legacy_marker": True}


def _refuse_shared(src: Path, what: str, fix: str) -> SystemExit:
    return SystemExit(f"--data-from {src}: {what}. {fix}, or drop --data-from to record this run's own data.")


def shared_data(
    src: Path,
    task: str,
    b: Budget,
    out: Path,
    landmark: bool = False,
    stale: str = "refuse",
    target_color: str | None = None,
    image_size: int | None = None,
) -> tuple[Path, Path]:
    """``--data-from``: the finished training and probe datasets of another lpaf-reproduce output folder
    ``src``, used read-only instead of recording them (any seed; the rest of their recorded settings must be
    what :func:`record` would record here).

    Writes ``out/data/SHARED_DATA`` (``src`` as given, resolved, and a copy of both datasets' markers) for the
    report. A dataset whose recording code changed since is refused unless ``stale`` is ``reuse`` (it cannot
    be re-recorded from here).

    Returns:
        The training and probe dataset roots under ``src``.

    Raises:
        SystemExit: ``src`` is this output folder, a dataset there is missing or unfinished, its settings
            differ (each difference named) or its code is stale, with what to do.
    """
    if src.resolve() == out.resolve():
        raise _refuse_shared(
            src, "that is this run's own output folder", "Name another lpaf-reproduce folder"
        )
    expected = record_plan(task, b, 0, landmark, target_color, image_size)
    markers: dict[str, dict] = {}
    differences = []
    for name, settings in expected.items():
        marker = src / "data" / name / DONE
        if not marker.exists():
            pointer = src / "data" / SHARED_DATA
            hint = (
                f" (it uses the data of {json.loads(pointer.read_text())['from']}: pass that folder)"
                if pointer.exists()
                else ""
            )
            raise _refuse_shared(
                src,
                f"{marker.parent} is not a finished recording (no {DONE}){hint}",
                f"Finish it first (lpaf-reproduce --parts record --output-dir {src} with this run's --task, "
                "--budget, --landmark and --sweep-step)",
            )
        recorded = legacy_record_marker(json.loads(marker.read_text()), marker.parent)
        old = recorded.get("settings")
        if old is None:
            raise _refuse_shared(
                src,
                f"{marker} records no settings (made before provenance was recorded)",
                f"Re-record it (lpaf-reproduce --parts record --stale=rerun --output-dir {src})",
            )
        differences += [
            f"data/{name} {key}: {old.get(key)!r} there, {settings.get(key)!r} here"
            for key in sorted((set(old) | set(settings)) - {"seed"})
            if old.get(key) != settings.get(key)
        ]
        markers[f"data/{name}"] = recorded
    if differences:
        raise SystemExit(
            f"--data-from {src}: its recorded data is not what this run would record (the seed may "
            "differ):\n  "
            + "\n  ".join(differences)
            + "\nName a folder recorded with this run's --task, --budget, --landmark, --image-size and --sweep-step (the "
            "probe's azimuths follow the sweep step), pass the ones it was recorded with, or drop --data-from "
            "to record this run's own data."
        )
    for name, recorded in markers.items():
        reasons = provenance.stale_reasons(recorded, "record", recorded["settings"])
        if not reasons:
            continue
        if stale != "reuse":
            raise _refuse_shared(
                src,
                f"{name} there is stale: " + "; ".join(reasons),
                "It is read-only from here: re-record it (lpaf-reproduce --parts record --stale=rerun "
                f"--output-dir {src}), pass --stale=reuse to use it anyway",
            )
        print(f"warning: using {src / name} although " + "; ".join(reasons), flush=True)
    for name in RECORDINGS:
        if (out / "data" / name / DONE).exists():
            print(f"note: {out / 'data' / name} is not used (--data-from {src})", flush=True)
    atomic_write_json(
        out / "data" / SHARED_DATA, {"from": str(src), "path": str(src.resolve()), "markers": markers}
    )
    return src / "data" / "train", src / "data" / "probe"


def check_recorded_scene(out: Path, landmark: bool | None) -> None:
    """Stop when the datasets already recorded under ``out`` show another scene than ``landmark`` asks for: the
    parts after ``record`` train and evaluate on them (``record`` itself checks this through its markers).

    A marker from before the landmark existed has no ``landmark`` setting: its scene is the symmetric table.
    ``landmark`` None (a task without one): nothing to check."""
    if landmark is None:
        return
    for root in (out / "data" / "train", out / "data" / "probe"):
        marker = root / DONE
        if not marker.exists():
            continue
        settings = legacy_record_marker(json.loads(marker.read_text()), root).get("settings") or {}
        recorded = bool(settings.get("landmark", False))
        if recorded != landmark:
            scene = {
                True: "the scene with the landmark (--landmark, the default)",
                False: "the symmetric table without the landmark (--no-landmark)",
            }
            raise SystemExit(
                f"{root} was recorded on {scene[recorded]}, and this command asks for {scene[landmark]}: pass "
                f"{'--landmark' if recorded else '--no-landmark'} to go on with this output folder, or use another "
                "--output-dir."
            )


def checkpoint_dir(out: Path, run: str, step: int | None = None) -> Path:
    ckpts = out / "train" / run / "checkpoints"
    return (ckpts / ("last" if step is None else f"{step:06d}")) / "pretrained_model"


def train(
    task: str,
    b: Budget,
    runs: list[Run],
    data: Path,
    out: Path,
    seed: int,
    timer: Timer,
    device: str | None = None,
    stale: str = "refuse",
) -> None:
    dataset = json.loads((data / DONE).read_text()).get("settings") if (data / DONE).exists() else None
    for run in runs:
        run_dir = out / "train" / run.name
        parent = out / "train" / run.init / DONE if run.init else None
        run_settings = asdict(run)
        if (
            run.init_flag == "policy.path"
        ):  # the default: folders trained before the field existed stay current
            del run_settings["init_flag"]
        settings = {
            "run": run_settings,
            "task": task,
            "dataset": dataset,
            "batch_size": b.batch_size,
            "save_freq": min(b.save_freq, run.steps),
            "seed": seed,
            "device": device,
            # the run it starts from, as recorded when it finished (a re-run parent makes this one stale)
            "init_code": json.loads(parent.read_text()).get("code") if parent and parent.exists() else None,
        }
        if b.num_workers is not None:  # (absent otherwise: runs finished before the field stay current)
            settings["num_workers"] = b.num_workers
        if finished(run_dir / DONE, "train", settings, stale):
            continue
        if (run_dir / DONE).exists():  # stale: train it again from scratch
            shutil.rmtree(run_dir)
        t0 = time.perf_counter()
        last = checkpoint_dir(out, run.name)
        if (last / "train_config.json").exists():  # interrupted: continue from the last checkpoint
            cmd = [
                bin_script("lerobot-train"),
                f"--config_path={last / 'train_config.json'}",
                "--resume=true",
            ]
        else:
            if run_dir.exists():  # died before its first checkpoint: nothing worth keeping
                shutil.rmtree(run_dir)
            stage_cfg = CONFIGS_DIR / task / f"{run.stage}.json"
            if not stage_cfg.exists():
                raise FileNotFoundError(f"no stage config {stage_cfg}")
            cmd = [
                bin_script("lerobot-train"),
                f"--config_path={stage_cfg}",
                f"--dataset.root={data}",
                "--dataset.repo_id=local/train",
                f"--output_dir={run_dir}",
                f"--job_name={run.name}",
                f"--steps={run.steps}",
                f"--batch_size={b.batch_size}",
                f"--seed={seed}",
                f"--save_freq={min(b.save_freq, run.steps)}",
                "--policy.push_to_hub=false",
                "--trackio.enable=false",
            ]
            if b.num_workers is not None:
                cmd.append(f"--num_workers={b.num_workers}")
            if run.init is not None:
                cmd.append(f"--{run.init_flag}={checkpoint_dir(out, run.init, run.init_step)}")
            cmd += [f"--{k}={v}" for k, v in run.overrides.items()]
        if device:
            cmd.append(f"--policy.device={device}")
        run_cmd(cmd, out / "logs" / f"train_{run.name}.log")
        atomic_write_json(run_dir / DONE, provenance.record_for("train", settings))
        timer(f"train/{run.name}", time.perf_counter() - t0)


def policy_paths(out: Path, evaluate: dict[str, str]) -> dict[str, Path]:
    return {label: checkpoint_dir(out, run) for label, run in evaluate.items()}


def offline(paths: dict[str, Path], probe: Path, out: Path, timer: Timer) -> None:
    paths = {label: path for label, path in paths.items() if label not in ORACLES}  # rollouts only
    res = out / "offline" / "offline_error.json"
    if res.exists() and set(json.loads(res.read_text())["policies"]) == set(paths):
        return
    t0 = time.perf_counter()
    cmd = [
        bin_script("lpaf-offline-error"),
        f"--dataset.root={probe}",
        "--dataset.repo_id=local/probe",
        f"--output-dir={out / 'offline'}",
        f"--labels={','.join(paths)}",
    ]
    cmd += [f"--policy.path={p}" for p in paths.values()]
    run_cmd(cmd, out / "logs" / "offline.log")
    timer("offline", time.perf_counter() - t0)


def only_policies_changed(old: dict, plan: dict) -> bool:
    """Whether sweep ``plan`` is the finished ``old`` one with other policies (some added, some left out) and
    nothing else changed: every label in both still names the same checkpoint. Then the part runs for ``plan``'s
    policies, and the cells already in its store are not evaluated again."""
    rest = {k: v for k, v in plan.items() if k != "policies"}
    old_policies, new_policies = old.get("policies") or {}, plan["policies"]
    return (
        {k: v for k, v in old.items() if k != "policies"} == rest
        and all(new_policies[label] == old_policies[label] for label in set(old_policies) & set(new_policies))
        and not set(new_policies) <= set(old_policies)
    )


@dataclass(frozen=True)
class EvalScene:
    """What every evaluation part of one experiment shares: the task and its scene, the training seed, the
    evaluation layouts (``eval_seed``) and what to do with a stale finished part. One bundle, so the orbit and
    the camera moves always evaluate the same scene on the same layouts.

    Args:
        task: env type (buttons3d, pusht3d, metaworld_mv).
        seed: the training seed (``--seed``).
        landmark: the scene with the landmark (``--env.landmark``), else the symmetric table; None: a task
            without one (metaworld_mv).
        stale: ``--stale`` (refuse, rerun or keep).
        eval_seed: ``--eval-seed`` (None: training ``seed`` + 200000).
        target_color: the button every episode names (``--env.target_color``), for policies with no instruction.
        image_size: the side of the env's camera images (``--env.image_size``), that of the recorded data
            (None: the env's default, 96 px, the recorder's default).
    """

    task: str
    seed: int
    landmark: bool | None = True
    stale: str = "refuse"
    eval_seed: int | None = None
    target_color: str | None = None
    image_size: int | None = None

    def first_seed(self, part: str) -> int:
        """The episode seed of the first episode of evaluation ``part``."""
        return first_episode_seed(part, self.seed, self.eval_seed)

    def env_args(self) -> list[str]:
        """The ``--env.*`` flags of the scene (the landmark passed either way where the task has one) and of the
        task's recipe (:func:`.plan.task_recipe`: metaworld_mv's tasks and time limit)."""
        flags = [f"--env.type={self.task}"]
        flags += [] if self.landmark is None else [f"--env.landmark={str(self.landmark).lower()}"]
        flags += [f"--env.target_color={self.target_color}"] if self.target_color else []
        recipe = task_recipe(self.task)
        flags += [f"--env.task={recipe.metaworld_task}"] if recipe.metaworld_task else []
        flags += [f"--env.episode_length={recipe.episode_length}"] if recipe.episode_length else []
        return flags + ([f"--env.image_size={self.image_size}"] if self.image_size is not None else [])


def run_sweep(
    scene: EvalScene,
    name: str,
    plan: dict,
    grid_args: list[str],
    paths: dict[str, Path],
    out: Path,
    timer: Timer,
) -> None:
    """One ``lpaf-sweep`` of ``paths`` into ``out / name`` over the cameras of ``grid_args`` in ``scene``,
    skipped when it finished with ``plan`` (its ``seed`` the first episode's; ``target_color``, ``image_size`` and
    the task recipe's ``metaworld_task`` and ``episode_length`` are added to it only when set, so that parts
    finished before them existed stay current); an interrupted one skips the cells it evaluated."""
    if scene.target_color:
        plan = {**plan, "target_color": scene.target_color}
    if scene.image_size is not None:
        plan = {**plan, "image_size": scene.image_size}
    recipe = task_recipe(scene.task)
    for key in ("metaworld_task", "episode_length"):
        if getattr(recipe, key) is not None:
            plan = {**plan, key: getattr(recipe, key)}
    done = out / name / DONE
    old = (json.loads(done.read_text()).get("settings") or {}) if done.exists() else None
    if old is not None and only_policies_changed(old, plan):
        # Other policies only: evaluate the new ones' cells; the finished cells stay unless their code is stale.
        force = not finished(done, "sweep", old, scene.stale)
    elif finished(done, "sweep", plan, scene.stale):
        return
    else:
        force = done.exists()  # stale: evaluate every cell again
    t0 = time.perf_counter()
    cmd = [
        bin_script("lpaf-sweep"),
        f"--output-dir={out / name}",
        *grid_args,
        f"--seed={plan['seed']}",
        f"--labels={','.join(paths)}",
        f"--oracle-labels={','.join(label for label in paths if label in ORACLES)}",
        f"--eval.batch_size={EVAL_BATCH}",
        *scene.env_args(),
        *(["--force"] if force else []),
    ]
    cmd += [f"--policy.path={p}" for p in paths.values()]
    run_cmd(cmd, out / "logs" / f"{name}.log")
    atomic_write_json(done, provenance.record_for("sweep", plan))
    timer(name, time.perf_counter() - t0)


def sweep(scene: EvalScene, b: Budget, paths: dict[str, Path], out: Path, timer: Timer) -> None:
    """``b.sweep_episodes`` episodes per policy at every azimuth of the budget's sweep, episode ``i`` at every
    azimuth with episode seed ``E + i`` (``E`` = ``eval_seed``, by default training ``seed`` + 200000)."""
    plan = {
        "policies": {k: str(v) for k, v in paths.items()},
        "azimuths": sweep_azimuths(b),
        "episodes": b.sweep_episodes,
        "seed": scene.first_seed("sweep"),
    }
    grid = [
        f"--azimuths={','.join(str(a) for a in sweep_azimuths(b))}",
        f"--n-episodes={b.sweep_episodes}",
    ]
    run_sweep(scene, "sweep", plan, grid, paths, out, timer)


def moves(scene: EvalScene, kind: str, n: int, paths: dict[str, Path], out: Path, timer: Timer) -> None:
    """``n`` episodes per policy at random camera poses of ``move_set(task, kind)`` (lpaf-sweep --remount.*; none:
    the reference pose), the appearance parts (``APPEARANCE_MOVES``) also with the scene's look drawn per episode
    from ``APPEARANCE_SET`` (lpaf-sweep --appearance); episode ``i`` with episode seed ``E + EVAL_SEED_OFFSET[kind]
    + i``, ``E`` = ``eval_seed`` (by default training ``seed`` + 200000). An oracle label rectifies each episode
    with the exact homography of that episode's camera pose."""
    plan = {
        "policies": {k: str(v) for k, v in paths.items()},
        "ranges": move_set(scene.task, kind),
        "episodes": n,
        "seed": scene.first_seed(kind),
    }
    grid = [f"--remount.n={n}", *[f"--remount.{k}={v}" for k, v in plan["ranges"].items()]]
    if kind in APPEARANCE_MOVES:
        plan["appearance"] = APPEARANCE_SET
        grid.append(f"--appearance={APPEARANCE_SET}")
    run_sweep(scene, kind, plan, grid, paths, out, timer)


HEATMAP_POLICIES = ("lpaf_mlp", "lpaf_mixer", "lpaf_warp")
HEATMAP_AZIMUTHS = (
    -90,
    -40,
    40,
    90,
)  # two held-out viewpoints between the training views, two training views


def heatmaps(b: Budget, paths: dict[str, Path], probe: Path, out: Path, timer: Timer) -> None:
    """Latent-similarity heatmaps (paper Fig. 3) of the fusion policies on the first frame of a held-out probe
    episode, for the azimuths of ``HEATMAP_AZIMUTHS`` the probe dataset has."""
    keys = [aux_stream_key(a) for a in HEATMAP_AZIMUTHS if a in sweep_azimuths(b)]
    t0 = time.perf_counter()
    for label in HEATMAP_POLICIES:
        dest = out / "heatmap" / label
        if label not in paths or (dest / "heatmap.json").exists():
            continue
        run_cmd(
            [
                bin_script("lpaf-heatmap"),
                f"--policy.path={paths[label]}",
                f"--dataset.root={probe}",
                "--dataset.repo_id=local/probe",
                "--frames=0",
                f"--aux-keys={','.join(keys)}",
                f"--output-dir={dest}",
            ],
            out / "logs" / f"heatmap_{label}.log",
        )
    timer("heatmap", time.perf_counter() - t0)
