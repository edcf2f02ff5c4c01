"""``lpaf-reproduce``: the whole moved-camera experiment in one idempotent, resumable command.

    lpaf-reproduce --task buttons3d --budget small --output-dir runs/buttons3d_small

Parts, each skipped when its outputs already exist (re-running after an interruption continues where it
stopped; a training run that was cut off resumes from its last checkpoint with ``lerobot-train --resume``):

1. ``record``  : the multiview training dataset (reference 0 deg, auxiliary +-45 / +-90 deg, wrist) and a
                 held-out probe dataset seen from every sweep azimuth (``lpaf-record``);
2. ``train``   : every policy through the real ``lerobot-train`` with the stage configs in ``configs/<task>/``
                 (same encoder and the same total number of gradient steps for every policy);
3. ``offline`` : the paired-view offline action error per azimuth (``lpaf-offline-error``);
4. ``heatmap`` : latent-similarity heatmaps of the fusion policies on a held-out frame (``lpaf-heatmap``);
5. ``sweep``   : closed-loop success per azimuth with lerobot-eval's rollout code (``lpaf-sweep``);
6. ``report``  : ``summary.json`` and ``results.md`` (tables, ablations) from the outputs above.

Policies (main comparison):
  reference   stage 1 only, trained for the whole budget (the paper's baseline)
  mixing      no fusion, action loss on a random global stream per sample (multi-view data mixing)
  wrist_only  the wrist camera alone (no global view): how much the global view is needed at all
  affine      FTM-style per-channel affine fusion, stages 2+3 on the reference run's stage-1 checkpoint
  lpaf_mlp    the paper's per-token MLP fusion, stages 1-3
  lpaf_mixer  ours: token+channel-mixing MLP fusion, stages 1-3
  lpaf_attn   ours: attention fusion (input-dependent token routing), stages 1-3
  lpaf_warp   ours: predicts the camera's turn and resamples the token grid with a learned homography of it
              (then the paper's per-token MLP), stages 1-3
  lpaf_warp_mix  lpaf_warp's stages 2-3 on the mixing run's stage-1 checkpoint (fusion stacked with mixing)
Controls (same stage-1 checkpoint as the fusion policies, same remaining steps):
  none_ft     stage 3 with fusion_type=none: fine-tuning on reference/auxiliary pairs without a fusion module
  mixing_cont multi-view mixing continued from the reference checkpoint
Ablations (``--ablations``): mse alignment, one-pass view curriculum, stage 3 with the policy frozen,
without the wrist camera (reference and lpaf_mlp), and stage 3 at stage 1's learning rate; the first three also
for lpaf_warp (``warp_mse``, ``warp_onepass``, ``warp_frozen``), and lpaf_warp without its synthetic turned
views (``warp_noaug``).

Stage 1 of the fusion policies is the reference run's checkpoint at step S1, so that stage 1 + 2 + 3 = S steps
for every fusion policy and the reference run has S steps too.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from lerobot_lpaf.tools import provenance
from lerobot_lpaf.tools.io import atomic_write_json, atomic_write_text
from lerobot_lpaf.tools.record import aux_stream_key
from lerobot_lpaf.tools.stats import wilson_interval

CONFIGS_DIR = Path(__file__).resolve().parents[2] / "configs"
DONE = "LPAF_DONE.json"


@dataclass(frozen=True)
class Budget:
    """How big each part of the experiment is."""

    episodes: int  # training episodes recorded (each with every camera stream)
    probe_episodes: int  # held-out episodes for the paired-view offline error
    steps: int  # total gradient steps per policy
    stage_split: tuple[float, float, float]  # share of `steps` for stages 1, 2, 3 of the fusion policies
    batch_size: int
    sweep_step_deg: int  # azimuth grid step of the sweep (-90..90)
    sweep_episodes: int  # closed-loop episodes per viewpoint and policy
    save_freq: int  # checkpoint period of each training run (resume granularity)


BUDGETS = {
    "smoke": Budget(
        episodes=4,
        probe_episodes=2,
        steps=20,
        stage_split=(0.5, 0.2, 0.3),
        batch_size=8,
        sweep_step_deg=90,
        sweep_episodes=2,
        save_freq=10,
    ),
    "small": Budget(
        episodes=300,
        probe_episodes=10,
        steps=800,
        stage_split=(0.5, 0.2, 0.3),
        batch_size=64,
        sweep_step_deg=30,
        sweep_episodes=20,
        save_freq=200,
    ),
    "full": Budget(
        episodes=2000,
        probe_episodes=20,
        steps=1200,
        stage_split=(0.5, 0.2, 0.3),
        batch_size=64,
        sweep_step_deg=10,
        sweep_episodes=50,
        save_freq=300,
    ),
}


@dataclass
class Run:
    """One ``lerobot-train`` invocation: a stage config, where it starts from, CLI overrides, its steps."""

    name: str
    stage: str  # stage1_action | stage2_fusion | stage3_joint (a file in configs/<task>/)
    steps: int
    init: str | None = None  # name of the run whose checkpoint this one starts from
    init_step: int | None = None  # that run's checkpoint step (None = its last)
    overrides: dict[str, str] = field(default_factory=dict)


# The paper's ablations of lpaf_mlp, then the same ones of lpaf_warp plus its synthetic turned views (``warp_``).
ABLATIONS = (
    "mse",
    "onepass",
    "frozen",
    "nowrist",
    "s3lr",
    "warp_mse",
    "warp_onepass",
    "warp_frozen",
    "warp_noaug",
)


def stage_lr(task: str, stage: str) -> float:
    """``policy.optimizer_lr`` of ``configs/<task>/<stage>.json``."""
    path = CONFIGS_DIR / task / f"{stage}.json"
    try:
        return float(json.loads(path.read_text())["policy"]["optimizer_lr"])
    except (OSError, KeyError, ValueError) as err:
        raise ValueError(f"{path}: expected a JSON train config with policy.optimizer_lr ({err})") from err


def plan_runs(
    b: Budget, ablations: bool | set[str] | frozenset[str], stage1_lr: float = 1e-3
) -> tuple[list[Run], dict[str, str]]:
    """The training runs in dependency order, and {policy label: final run name} for evaluation.

    ``ablations``: True for all of ``ABLATIONS``, or the subset to plan. ``stage1_lr``: the task's stage-1
    learning rate, which the ``s3lr`` ablation uses for stage 3."""
    chosen = set(ABLATIONS) if ablations is True else set(ablations or ())
    unknown = chosen - set(ABLATIONS)
    if unknown:
        raise ValueError(f"unknown ablations {sorted(unknown)}, expected a subset of {list(ABLATIONS)}")
    s1 = max(1, round(b.steps * b.stage_split[0]))
    s2 = max(1, round(b.steps * b.stage_split[1]))
    s3 = max(1, b.steps - s1 - s2)
    if s1 % b.save_freq:
        raise ValueError(
            f"stage-1 length {s1} must be a multiple of save_freq {b.save_freq}: the fusion policies "
            "start from the reference run's checkpoint at that step"
        )
    runs = [
        Run("reference", "stage1_action", b.steps),
        Run("mixing", "stage1_action", b.steps, overrides={"policy.view_mixing": "true"}),
        # The wrist camera alone (no global view at all): what the global view adds over it.
        Run(
            "wrist_only",
            "stage1_action",
            b.steps,
            overrides={
                "policy.reference_image_key": "observation.images.wrist",
                "policy.wrist_image_keys": "[]",
                "policy.auxiliary_image_keys": "[]",
            },
        ),
    ]
    evaluate = {"reference": "reference", "mixing": "mixing", "wrist_only": "wrist_only"}

    def chain(
        label: str,
        fusion: str,
        s2_over: dict[str, str] | None = None,
        s3_over: dict[str, str] | None = None,
        stage1: str = "reference",
    ) -> None:
        # Two curriculum groups (+-45, then +-90): the second joins halfway through stage 2.
        runs.append(
            Run(
                f"{label}_s2",
                "stage2_fusion",
                s2,
                init=stage1,
                init_step=s1,
                overrides={
                    "policy.fusion_type": fusion,
                    "policy.curriculum_steps_per_view": str(max(1, s2 // 2)),
                    **(s2_over or {}),
                },
            )
        )
        runs.append(Run(f"{label}_s3", "stage3_joint", s3, init=f"{label}_s2", overrides=dict(s3_over or {})))
        evaluate[label] = f"{label}_s3"

    chain("affine", "affine")
    chain("lpaf_mlp", "mlp")
    chain("lpaf_mixer", "mixer")

    def paper_ablations(prefix: str, base: str, fusion: str) -> None:
        """The paper's alignment-loss, curriculum and frozen-policy ablations of the ``base`` chain."""
        if f"{prefix}mse" in chosen:
            chain(f"{base}_mse", fusion, {"policy.alignment_loss": "mse"}, {"policy.alignment_loss": "mse"})
        if f"{prefix}onepass" in chosen:
            one_pass = {"policy.curriculum": "one_pass"}
            chain(f"{base}_onepass", fusion, one_pass, one_pass)
        if f"{prefix}frozen" in chosen:
            frozen = Run(
                f"{base}_frozen_s3",
                "stage3_joint",
                s3,
                init=f"{base}_s2",
                overrides={"policy.freeze_policy": "true"},
            )
            runs.append(frozen)
            evaluate[f"{base}_frozen"] = frozen.name

    paper_ablations("", "lpaf_mlp", "mlp")
    if "nowrist" in chosen:
        nowrist = {"policy.wrist_image_keys": "[]"}
        runs.append(Run("reference_nowrist", "stage1_action", b.steps, overrides=nowrist))
        evaluate["reference_nowrist"] = "reference_nowrist"
        chain("lpaf_mlp_nowrist", "mlp", nowrist, nowrist, stage1="reference_nowrist")
    if "s3lr" in chosen:  # stage 3 at stage 1's learning rate instead of the stage-3 config's (10x lower)
        runs.append(
            Run(
                "lpaf_mlp_s3lr_s3",
                "stage3_joint",
                s3,
                init="lpaf_mlp_s2",
                overrides={"policy.optimizer_lr": f"{stage1_lr:g}"},
            )
        )
        evaluate["lpaf_mlp_s3lr"] = "lpaf_mlp_s3lr_s3"
    # Controls of the fusion chains, from the same stage-1 checkpoint and for the same remaining steps:
    # fine-tuning on the auxiliary views without any fusion (stage 3 with fusion none; its stage 2 would train
    # nothing), and multi-view mixing continued from the reference checkpoint.
    runs.append(
        Run(
            "none_ft_s3",
            "stage3_joint",
            s2 + s3,
            init="reference",
            init_step=s1,
            overrides={"policy.fusion_type": "none"},
        )
    )
    evaluate["none_ft"] = "none_ft_s3"
    runs.append(
        Run(
            "mixing_cont",
            "stage1_action",
            s2 + s3,
            init="reference",
            init_step=s1,
            overrides={"policy.view_mixing": "true"},
        )
    )
    evaluate["mixing_cont"] = "mixing_cont"
    # Ours, planned last: input-dependent token routing (what a per-token or fixed-mixing map lacks).
    chain("lpaf_attn", "attention")
    # Ours: an input-dependent resampling of the token grid by the predicted turn of the camera.
    chain("lpaf_warp", "warp")
    # Ours stacked with multi-view data: the warp chain on the mixing run's stage-1 checkpoint.
    chain("lpaf_warp_mix", "warp", {"policy.view_mixing": "false"}, stage1="mixing")
    paper_ablations("warp_", "lpaf_warp", "warp")
    if "warp_noaug" in chosen:  # the turn predictor learns from the recorded streams only
        noaug = {"policy.fusion_pose_augment_deg": "0"}
        chain("lpaf_warp_noaug", "warp", noaug, noaug)
    return runs, evaluate


def select_policies(
    runs: list[Run], evaluate: dict[str, str], policies: set[str] | None
) -> tuple[list[Run], dict[str, str]]:
    """Keep only the policies named in ``policies`` (None: all) and the runs they start from."""
    if policies is None:
        return runs, evaluate
    unknown = policies - set(evaluate)
    if unknown:
        raise ValueError(f"unknown policies {sorted(unknown)}, expected a subset of {list(evaluate)}")
    by_name = {r.name: r for r in runs}
    needed: set[str] = set()
    for label in policies:
        name: str | None = evaluate[label]
        while name is not None and name not in needed:
            needed.add(name)
            name = by_name[name].init
    return [r for r in runs if r.name in needed], {k: v for k, v in evaluate.items() if k in policies}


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


STALE_CHOICES = ("refuse", "rerun", "reuse")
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


def sweep_azimuths(b: Budget) -> list[int]:
    return list(range(-90, 91, b.sweep_step_deg))


def record(
    task: str, b: Budget, out: Path, seed: int, timer: Timer, landmark: bool = False, stale: str = "refuse"
) -> tuple[Path, Path]:
    data, probe = out / "data" / "train", out / "data" / "probe"
    t0 = time.perf_counter()
    for root, n, s, aux in (
        (data, b.episodes, seed, "-90,-45,45,90"),
        (probe, b.probe_episodes, seed + 100_000, ",".join(str(a) for a in sweep_azimuths(b) if a != 0)),
    ):
        settings = {"task": task, "episodes": n, "seed": s, "aux_azimuths": aux, "landmark": landmark}
        if finished(root / DONE, "record", settings, stale):
            continue
        if root.exists():  # interrupted or stale: record it anew
            shutil.rmtree(root)
        run_cmd(
            [
                bin_script("lpaf-record"),
                f"--task={task}",
                f"--root={root}",
                f"--repo-id=local/{root.name}",
                f"--num-episodes={n}",
                f"--seed={s}",
                f"--aux-azimuths={aux}",
                *(["--landmark"] if landmark else []),
            ],
            out / "logs" / f"record_{root.name}.log",
        )
        atomic_write_json(root / DONE, provenance.record_for("record", settings))
    timer("record", time.perf_counter() - t0)
    return data, probe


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
        settings = {
            "run": asdict(run),
            "task": task,
            "dataset": dataset,
            "batch_size": b.batch_size,
            "save_freq": min(b.save_freq, run.steps),
            "seed": seed,
            "device": device,
            # the run it starts from, as recorded when it finished (a re-run parent makes this one stale)
            "init_code": json.loads(parent.read_text()).get("code") if parent and parent.exists() else None,
        }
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
            if run.init is not None:
                cmd.append(f"--policy.path={checkpoint_dir(out, run.init, run.init_step)}")
            cmd += [f"--{k}={v}" for k, v in run.overrides.items()]
        if device:
            cmd.append(f"--policy.device={device}")
        run_cmd(cmd, out / "logs" / f"train_{run.name}.log")
        atomic_write_json(run_dir / DONE, provenance.record_for("train", settings))
        timer(f"train/{run.name}", time.perf_counter() - t0)


def policy_paths(out: Path, evaluate: dict[str, str]) -> dict[str, Path]:
    return {label: checkpoint_dir(out, run) for label, run in evaluate.items()}


def offline(paths: dict[str, Path], probe: Path, out: Path, timer: Timer) -> None:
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


def sweep(
    task: str,
    b: Budget,
    paths: dict[str, Path],
    out: Path,
    seed: int,
    timer: Timer,
    landmark: bool = False,
    stale: str = "refuse",
) -> None:
    done = out / "sweep" / DONE
    plan = {
        "policies": {k: str(v) for k, v in paths.items()},
        "azimuths": sweep_azimuths(b),
        "episodes": b.sweep_episodes,
        "seed": seed + 200_000,
    }
    if finished(done, "sweep", plan, stale):
        return
    force = done.exists()  # stale: evaluate every cell again
    t0 = time.perf_counter()
    cmd = [
        bin_script("lpaf-sweep"),
        f"--env.type={task}",
        f"--output-dir={out / 'sweep'}",
        f"--azimuths={','.join(str(a) for a in sweep_azimuths(b))}",
        f"--n-episodes={b.sweep_episodes}",
        f"--seed={seed + 200_000}",
        f"--labels={','.join(paths)}",
        f"--eval.batch_size={EVAL_BATCH}",
        *([f"--env.landmark={str(landmark).lower()}"] if landmark else []),
        *(["--force"] if force else []),
    ]
    cmd += [f"--policy.path={p}" for p in paths.values()]
    run_cmd(cmd, out / "logs" / "sweep.log")  # an interrupted sweep skips the viewpoints it has evaluated
    atomic_write_json(done, provenance.record_for("sweep", plan))
    timer("sweep", time.perf_counter() - t0)


# Random camera moves, each episode at a pose drawn from these ranges (the same poses for every policy):
# remounts change several pose parameters at once; small moves are a nudged or drifting reference camera.
MOVE_SETS = {
    "remount": {
        "azimuth": "-90,90",
        "elevation": "35,75",
        "distance": "0.8,1.05",
        "fovy": "35,60",
        "target_offset": "0.05",
        "roll": "10",
    },
    "small_moves": {"azimuth": "-10,10", "elevation": "50,60", "distance": "0.855,0.945"},
}
MOVE_SEED_OFFSET = {"remount": 300_000, "small_moves": 400_000}


def moves(
    task: str,
    kind: str,
    n: int,
    paths: dict[str, Path],
    out: Path,
    seed: int,
    timer: Timer,
    landmark: bool = False,
    stale: str = "refuse",
) -> None:
    """``n`` episodes per policy at random camera poses of ``MOVE_SETS[kind]`` (lpaf-sweep --remount.*)."""
    done = out / kind / DONE
    plan = {
        "policies": {k: str(v) for k, v in paths.items()},
        "ranges": MOVE_SETS[kind],
        "episodes": n,
        "seed": seed + MOVE_SEED_OFFSET[kind],
    }
    if finished(done, "sweep", plan, stale):
        return
    force = done.exists()
    t0 = time.perf_counter()
    cmd = [
        bin_script("lpaf-sweep"),
        f"--env.type={task}",
        f"--output-dir={out / kind}",
        f"--remount.n={n}",
        *[f"--remount.{k}={v}" for k, v in MOVE_SETS[kind].items()],
        f"--seed={plan['seed']}",
        f"--labels={','.join(paths)}",
        f"--eval.batch_size={EVAL_BATCH}",
        *([f"--env.landmark={str(landmark).lower()}"] if landmark else []),
        *(["--force"] if force else []),
    ]
    cmd += [f"--policy.path={p}" for p in paths.values()]
    run_cmd(cmd, out / "logs" / f"{kind}.log")
    atomic_write_json(done, provenance.record_for("sweep", plan))
    timer(kind, time.perf_counter() - t0)


def move_results(out: Path, kind: str) -> dict[str, dict] | None:
    """{policy: success, n, 95% interval} of the ``kind`` moves under ``out``, or None when not evaluated."""
    from lerobot_lpaf.tools.sweep_report import remount_summary
    from lerobot_lpaf.tools.sweep_store import REMOUNTS_JSON

    path = out / kind / REMOUNTS_JSON
    if not path.exists():
        return None
    rows = remount_summary(json.loads(path.read_text())["entries"])
    return {
        r["label"]: {
            "success": r["success_rate"],
            "n": r["n_episodes"],
            "n_success": r["n_success"],
            "ci95_low": r["ci95_low"],
            "ci95_high": r["ci95_high"],
        }
        for r in rows
    }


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


TRAINING_AZIMUTHS = (-90, -45, 0, 45, 90)


def _rate(entries: list[dict]) -> str:
    """'61.0% [51.2, 70.0] (61/100)' over a set of sweep entries (pooled episodes)."""
    k = sum(e["n_success"] for e in entries)
    n = sum(e["n_episodes"] for e in entries)
    if n == 0:
        return "-"
    lo, hi = wilson_interval(k, n)
    return f"{100 * k / n:.1f}% [{100 * lo:.1f}, {100 * hi:.1f}] ({k}/{n})"


def summary_tables(sweep_res: dict, offline_res: dict | None, labels: list[str]) -> list[str]:
    """Markdown tables: success by group of azimuths, success per azimuth, offline error per azimuth."""
    entries = [e for e in sweep_res["entries"] if e["label"] in labels]
    azimuths = sorted({e["azimuth_deg"] for e in entries})
    groups = {
        "reference view (0)": lambda a: a == 0,
        "mean over all": lambda a: True,
        "[0,30]": lambda a: abs(a) <= 30,
        "(30,60]": lambda a: 30 < abs(a) <= 60,
        "(60,90]": lambda a: 60 < abs(a) <= 90,
        "between training views": lambda a: a not in TRAINING_AZIMUTHS,
    }
    md = [
        "### Success rate (pooled episodes, 95% Wilson interval)",
        "",
        "| policy | " + " | ".join(groups) + " |",
        "|---" * (len(groups) + 1) + "|",
    ]
    for lab in labels:
        own = [e for e in entries if e["label"] == lab]
        md.append(
            f"| {lab} | "
            + " | ".join(_rate([e for e in own if f(e["azimuth_deg"])]) for f in groups.values())
            + " |"
        )
    md += [
        "",
        "### Success rate per azimuth",
        "",
        "| policy | " + " | ".join(f"{a:+.0f}" for a in azimuths) + " |",
        "|---" * (len(azimuths) + 1) + "|",
    ]
    for lab in labels:
        by_az = {e["azimuth_deg"]: e for e in entries if e["label"] == lab}
        md.append(
            f"| {lab} | "
            + " | ".join(f"{100 * by_az[a]['success_rate']:.0f}%" if a in by_az else "-" for a in azimuths)
            + " |"
        )
    if offline_res is None:
        return md
    off = offline_res["results"]
    off_az = sorted({float(a) for lab in labels if lab in off for a in off[lab]})
    md += [
        "",
        f"### Paired-view offline error (mean L2 over a {offline_res['horizon']}-step chunk, action units; "
        f"{offline_res['frames']} held-out frames)",
        "",
        "| policy | " + " | ".join(f"{a:+.0f}" for a in off_az) + " |",
        "|---" * (len(off_az) + 1) + "|",
    ]
    for lab in labels:
        if lab in off:
            md.append(f"| {lab} | " + " | ".join(f"{off[lab][f'{a:g}']['mean']:.1f}" for a in off_az) + " |")
    return md


# The paper's ablations (Tables 3-5 and the wrist study): variant name -> policy label, the first row the baseline.
ABLATION_TABLES = {
    "alignment loss": {"cos (lpaf_mlp)": "lpaf_mlp", "mse": "lpaf_mlp_mse"},
    "auxiliary views in stage 2": {"progressive (lpaf_mlp)": "lpaf_mlp", "one pass": "lpaf_mlp_onepass"},
    "policy in stage 3": {"trainable (lpaf_mlp)": "lpaf_mlp", "frozen": "lpaf_mlp_frozen"},
    "stage-3 learning rate": {"stage-3 config's (lpaf_mlp)": "lpaf_mlp", "stage 1's": "lpaf_mlp_s3lr"},
    "wrist camera": {
        "with (lpaf_mlp)": "lpaf_mlp",
        "without (lpaf_mlp)": "lpaf_mlp_nowrist",
        "with (reference)": "reference",
        "without (reference)": "reference_nowrist",
    },
    "alignment loss, warp": {"cos (lpaf_warp)": "lpaf_warp", "mse": "lpaf_warp_mse"},
    "auxiliary views in stage 2, warp": {
        "progressive (lpaf_warp)": "lpaf_warp",
        "one pass": "lpaf_warp_onepass",
    },
    "policy in stage 3, warp": {"trainable (lpaf_warp)": "lpaf_warp", "frozen": "lpaf_warp_frozen"},
    "synthetic turned views, warp": {"with (lpaf_warp)": "lpaf_warp", "without": "lpaf_warp_noaug"},
}


ABLATION_BASELINES = {
    "reference",
    "lpaf_mlp",
    "lpaf_warp",
}  # the main-comparison policies the ablations are compared with


def ablation_tables(sweep_res: dict, labels: list[str]) -> list[str]:
    """The paper-style ablation table: mean success over all azimuths (and the (60,90] bin) per variant."""
    rows = []
    for study, variants in ABLATION_TABLES.items():
        present = {name: lab for name, lab in variants.items() if lab in labels}
        if not set(present.values()) - ABLATION_BASELINES:  # none of this study's ablation runs was evaluated
            continue
        for name, lab in present.items():
            own = [e for e in sweep_res["entries"] if e["label"] == lab]
            far = [e for e in own if abs(e["azimuth_deg"]) > 60]
            rows.append(f"| {study} | {name} | {_rate(own)} | {_rate(far)} |")
    if not rows:
        return []
    return [
        "",
        "### Ablations (mean success over all azimuths, pooled episodes, 95% Wilson interval)",
        "",
        "| study | variant | mean over all | (60,90] |",
        "|---|---|---|---|",
        *rows,
    ]


def run_provenance(out: Path) -> dict[str, dict]:
    """{part: commit, dirty flag, LeRobot version, fingerprint and settings} of every finished part under ``out``
    (recordings ``data/<name>``, training runs ``train/<name>``, the sweep), read from their marker files."""
    markers = {f"data/{p.parent.name}": p for p in sorted((out / "data").glob(f"*/{DONE}"))}
    markers |= {f"train/{p.parent.name}": p for p in sorted((out / "train").glob(f"*/{DONE}"))}
    if (out / "sweep" / DONE).exists():
        markers["sweep"] = out / "sweep" / DONE
    runs = {}
    for name, marker in markers.items():
        recorded = json.loads(marker.read_text())
        code = recorded.get("code") or {"commit": "unrecorded", "dirty": None}
        runs[name] = {**code, "settings": recorded.get("settings")}
    return runs


def report(
    task: str,
    budget: str,
    out: Path,
    evaluate: dict[str, str],
    seed: int,
    ablations: str = "",
    landmark: bool = False,
    policies: str = "",
) -> Path:
    """summary.json + results.md from the outputs of the parts that ran (no number that they did not produce);
    the parts whose outputs are missing are named in both."""
    sources = {"sweep": out / "sweep" / "results.json", "offline": out / "offline" / "offline_error.json"}
    missing = [part for part, path in sources.items() if not path.exists()]
    sweep_res = json.loads(sources["sweep"].read_text()) if "sweep" not in missing else {"entries": []}
    offline_res = json.loads(sources["offline"].read_text()) if "offline" not in missing else None
    move_res = {kind: move_results(out, kind) for kind in MOVE_SETS}
    missing += [kind for kind, res in move_res.items() if res is None]
    timings = json.loads((out / "timings.json").read_text())
    commit = (
        subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=CONFIGS_DIR.parent
        ).stdout.strip()
        or "unknown"
    )
    b = BUDGETS[budget]
    summary = {
        "task": task,
        "budget": budget,
        "budget_settings": asdict(b),
        "seed": seed,
        "commit": commit,
        "command": f"lpaf-reproduce --task {task} --budget {budget} --seed {seed}"
        + (" --landmark" if landmark else "")
        + (f" --ablations {ablations}" if ablations else "")
        + (f" --policies {policies}" if policies else ""),
        "landmark": landmark,
        "policies": evaluate,
        "code": provenance.code_state(),
        "runs": run_provenance(out),
        "missing_parts": missing,
        "sweep": sweep_res,
        "offline": offline_res,
        **{kind: res for kind, res in move_res.items() if res is not None},
        "timings_s": timings,
    }
    atomic_write_json(out / "summary.json", summary)
    md = [
        f"## {task}, budget `{budget}` (seed {seed}, commit {commit})",
        "",
        f"Command: `{summary['command']}`. {b.episodes} training episodes, {b.steps} gradient steps of batch "
        f"{b.batch_size} per policy, {b.sweep_episodes} episodes per viewpoint (seeds {seed + 200_000}+).",
        "",
    ]
    if missing:
        md += [f"Not in this report (their outputs are missing): {', '.join(missing)}.", ""]
    if sweep_res["entries"]:
        md += summary_tables(sweep_res, offline_res, list(evaluate))
        md += ablation_tables(sweep_res, list(evaluate))
    for kind, res in move_res.items():
        if res is None:
            continue
        ranges = ", ".join(f"{k} {v}" for k, v in MOVE_SETS[kind].items())
        md += [
            "",
            f"### {kind.replace('_', ' ').capitalize()}: each episode at a random camera pose ({ranges})",
            "",
            "| policy | success (95% Wilson interval) |",
            "|---|---|",
        ]
        md += [
            f"| {lab} | {100 * r['success']:.1f}% [{100 * r['ci95_low']:.1f}, {100 * r['ci95_high']:.1f}] "
            f"({r['n_success']}/{r['n']}) |"
            for lab, r in res.items()
        ]
    md += ["", "### Wall time (s)", "", "| part | seconds |", "|---|---|"]
    md += [f"| {k} | {v} |" for k, v in timings.items()]
    atomic_write_text(out / "results.md", "\n".join(md) + "\n")
    return out / "results.md"


def publish(out: Path, dest: Path, readme: Path | None) -> None:
    """Copy the result data and plots to ``dest`` (committed with the repo) and, with ``readme``, replace the
    README's results block of this folder (between ``<!-- RESULTS:<dest name>:START -->`` and
    ``<!-- RESULTS:<dest name>:END -->``, so that one README can show several runs) by results.md."""
    dest.mkdir(parents=True, exist_ok=True)
    copies = {
        "summary.json": out / "summary.json",
        "results.md": out / "results.md",
        "results.csv": out / "sweep" / "results.csv",
        "success_vs_azimuth.png": out / "sweep" / "success_vs_azimuth.png",
        "offline_error.png": out / "offline" / "offline_error.png",
        **{f"{kind}.csv": out / kind / "remounts.csv" for kind in MOVE_SETS},
        **{f"{kind}_episodes.csv": out / kind / "remount_episodes.csv" for kind in MOVE_SETS},
    }
    for name, src in copies.items():
        if src.exists():  # the parts that ran (results.md names the missing ones)
            shutil.copy2(src, dest / name)
    # <policy>/heatmap_frame_000000.png -> heatmap_<policy>_frame_000000.png
    figures = {
        f"heatmap_{src.parent.name}_{src.name.removeprefix('heatmap_')}": src
        for src in sorted((out / "heatmap").glob("*/heatmap_frame_*.png"))
    }
    for name, src in figures.items():
        shutil.copy2(src, dest / name)
    if readme is None:
        return
    text = readme.read_text()
    startm, endm = f"<!-- RESULTS:{dest.name}:START -->", f"<!-- RESULTS:{dest.name}:END -->"
    if startm not in text or endm not in text:
        raise ValueError(
            f"{readme} has no {startm} ... {endm} block to replace: add the two markers where the results of "
            f"{dest.name} should go"
        )
    rel = dest.resolve().relative_to(readme.resolve().parent)
    body = (out / "results.md").read_text().replace("## ", "### ", 1)
    heat = "".join(
        f"![latent similarity, {src.parent.name}]({rel}/{name})\n" for name, src in figures.items()
    )
    if heat:
        heat = (
            "\nLatent similarity between the reference view's tokens and each auxiliary view's tokens, without "
            "and with the fusion (held-out frame; `lpaf-heatmap`):\n\n" + heat
        )
    plots = "".join(
        f"![{alt}]({rel}/{name})\n"
        for name, alt in (
            ("success_vs_azimuth.png", "success vs azimuth"),
            ("offline_error.png", "offline error"),
        )
        if (dest / name).exists() and copies[name].exists()
    )
    block = f"{startm}\n{body}\n{plots}{heat}{endm}"
    atomic_write_text(readme, text[: text.index(startm)] + block + text[text.index(endm) + len(endm) :])


PARTS = ("record", "train", "offline", "heatmap", "sweep", "remount", "small_moves", "report")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        prog="lpaf-reproduce", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--task", default="buttons3d", choices=("buttons3d", "pusht3d"), help="simulation (default buttons3d)"
    )
    p.add_argument(
        "--budget",
        default="small",
        choices=sorted(BUDGETS),
        help="smoke: minutes, for CI; small: about 45 minutes on 2 CPU cores; full: the README numbers",
    )
    p.add_argument(
        "--output-dir",
        default=None,
        help="everything goes here (default runs/<task>_<budget>, runs/<task>_landmark_<budget> with --landmark)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed for recording, training and the sweep's episodes"
    )
    p.add_argument(
        "--ablations",
        nargs="?",
        const=",".join(ABLATIONS),
        default="",
        help=f"also train and evaluate the paper's ablations: all of them, or a comma list of "
        f"{','.join(ABLATIONS)} (mse: mse alignment loss; onepass: all auxiliary views at once; frozen: "
        "stage 3 with the policy frozen; nowrist: reference and lpaf_mlp without the wrist camera; s3lr: stage 3 at "
        "stage 1's learning rate; warp_mse, warp_onepass, warp_frozen: the same as mse, onepass, frozen for "
        "lpaf_warp; warp_noaug: lpaf_warp without the synthetic turned views for its turn predictor)",
    )
    p.add_argument(
        "--landmark",
        action="store_true",
        help="record and evaluate with the scene's landmark behind the far wall (--env.landmark=true), which "
        "makes the global camera's azimuth visible in its image (without it the square table looks the same "
        "from azimuths 90 degrees apart)",
    )
    p.add_argument(
        "--policies",
        default="",
        help="comma list: train and evaluate only these policies (and the runs they start from), e.g. "
        "reference,mixing,lpaf_mlp on a small machine; a later run without it adds the others (default: all)",
    )
    p.add_argument(
        "--device",
        default=None,
        help="torch device for training (cpu, cuda, mps...); default: LeRobot's choice (cuda, then mps, then cpu)",
    )
    p.add_argument(
        "--sweep-step",
        type=int,
        default=None,
        help="azimuth step of the sweep in degrees (default: the budget's)",
    )
    p.add_argument(
        "--sweep-episodes",
        type=int,
        default=None,
        help="episodes per azimuth and policy (default: the budget's)",
    )
    p.add_argument(
        "--move-episodes",
        type=int,
        default=None,
        help="episodes per policy of the remount and small_moves parts (default: 4 x the sweep's per azimuth)",
    )
    p.add_argument(
        "--stale",
        default="refuse",
        choices=STALE_CHOICES,
        help="a finished part (recording, training run, sweep) whose recorded settings or code differ from now: "
        "refuse (stop and say why), rerun (redo it and what starts from it) or reuse (keep it, with a warning)",
    )
    p.add_argument("--parts", default=",".join(PARTS), help=f"comma-separated subset of {','.join(PARTS)}")
    p.add_argument(
        "--publish",
        default=None,
        help="after the report, copy result data and plots to this folder (e.g. examples/results/X)",
    )
    p.add_argument(
        "--ship",
        default=None,
        help="after the report, copy the final checkpoints of --ship-policies to this folder (e.g. "
        "examples/checkpoints/X), each with a model card (command, commits, measured success) and a regression "
        "sample (tests/test_shipped_checkpoints.py)",
    )
    p.add_argument(
        "--ship-policies",
        default="reference,mixing,lpaf_warp",
        help="comma list of the policies --ship copies (default: reference,mixing,lpaf_warp)",
    )
    p.add_argument(
        "--readme",
        default=None,
        help="with --publish: replace this README's <!-- RESULTS:<publish folder name>:START/END --> block by "
        "the report",
    )
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    parts = [x for x in args.parts.split(",") if x]
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise SystemExit(f"--parts: unknown {sorted(unknown)}, expected a subset of {list(PARTS)}")
    b = BUDGETS[args.budget]
    if args.sweep_step or args.sweep_episodes:
        b = replace(
            b,
            sweep_step_deg=args.sweep_step or b.sweep_step_deg,
            sweep_episodes=args.sweep_episodes or b.sweep_episodes,
        )
    out = Path(args.output_dir or f"runs/{args.task}{'_landmark' if args.landmark else ''}_{args.budget}")
    out.mkdir(parents=True, exist_ok=True)
    timer = Timer(out / "timings.json")
    try:
        runs, evaluate = plan_runs(
            b, {x for x in args.ablations.split(",") if x}, stage_lr(args.task, "stage1_action")
        )
        runs, evaluate = select_policies(
            runs, evaluate, {x for x in args.policies.split(",") if x} if args.policies else None
        )
    except ValueError as err:
        raise SystemExit(f"--ablations/--policies: {err}") from err
    data, probe = out / "data" / "train", out / "data" / "probe"
    if "record" in parts:
        data, probe = record(args.task, b, out, args.seed, timer, args.landmark, args.stale)
    if "train" in parts:
        train(args.task, b, runs, data, out, args.seed, timer, args.device, args.stale)
    paths = policy_paths(out, evaluate)
    if "offline" in parts:
        offline(paths, probe, out, timer)
    if "heatmap" in parts:
        heatmaps(b, paths, probe, out, timer)
    if "sweep" in parts:
        sweep(args.task, b, paths, out, args.seed, timer, args.landmark, args.stale)
    for kind in MOVE_SETS:
        if kind in parts:
            n = args.move_episodes or 4 * b.sweep_episodes
            moves(args.task, kind, n, paths, out, args.seed, timer, args.landmark, args.stale)
    if "report" in parts:
        md = report(
            args.task, args.budget, out, evaluate, args.seed, args.ablations, args.landmark, args.policies
        )
        print(f"wrote {md}")
    if args.publish:
        publish(out, Path(args.publish), Path(args.readme) if args.readme else None)
        print(f"published to {args.publish}" + (f" and {args.readme}" if args.readme else ""))
    if args.ship:
        from lerobot_lpaf.tools.ship import ship

        labels = [x for x in args.ship_policies.split(",") if x]
        missing = [x for x in labels if x not in evaluate]
        if missing:
            raise SystemExit(
                f"--ship-policies: {missing} are not among the evaluated policies {list(evaluate)}"
            )
        by_name = {r.name: r for r in runs}

        def chain(name: str | None) -> list[str]:
            return [] if name is None else [*chain(by_name[name].init), name]

        command = "lpaf-reproduce " + " ".join(argv if argv is not None else sys.argv[1:])
        shipped = ship(
            out,
            Path(args.ship),
            labels,
            policy_paths(out, {x: evaluate[x] for x in labels}),
            {x: chain(evaluate[x]) for x in labels},
            command,
        )
        print("shipped " + ", ".join(str(p) for p in shipped))
    print("timings (s): " + json.dumps(timer.data))


if __name__ == "__main__":
    main()
