"""lpaf-reproduce: the step accounting of the experiment plan, and the whole pipeline at the smoke budget
(record -> 3-stage lerobot-train chains -> paired-view offline error -> sweep -> report), re-run idempotently."""

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from lerobot_lpaf.tools.experiments.plan import (
    BUDGETS,
    ONE_CAMERA_REGRESSOR_STEPS_PER_S2,
    REGRESSOR_STEPS_PER_S2,
    TASK_BUDGETS,
    Budget,
    plan_runs,
)

# Every budget lpaf-reproduce can run: the shared ones and the tasks' own.
EVERY_BUDGET = {**BUDGETS, **{f"{task}_{name}": b for (task, name), b in TASK_BUDGETS.items()}}


@pytest.mark.parametrize("budget", sorted(EVERY_BUDGET))
def test_every_policy_gets_the_same_number_of_gradient_steps(budget):
    b = EVERY_BUDGET[budget]
    runs, evaluate = plan_runs(b, ablations=True)
    by_name = {r.name: r for r in runs}

    def total_steps(name: str) -> int:
        """The run's gradient steps and its ancestors', less a rectify stage 2's regressor-only steps (they
        train only the corner regressor, which no other policy has)."""
        run = by_name[name]
        own = run.steps - int(run.overrides.get("policy.fusion_regressor_steps", 0))
        if run.init is None:
            return own
        init_steps = run.init_step if run.init_step is not None else total_steps(run.init)
        return own + init_steps

    assert {label: total_steps(final) for label, final in evaluate.items()} == dict.fromkeys(
        evaluate, b.steps
    )
    # Every rectify chain's stage 2 starts with REGRESSOR_STEPS_PER_S2 x its fusion steps of the regressor alone,
    # ONE_CAMERA_REGRESSOR_STEPS_PER_S2 x in the one-camera mode.
    for name, run in by_name.items():
        if run.overrides.get("policy.fusion_type") == "rectify" and run.stage == "stage2_fusion":
            warm = int(run.overrides["policy.fusion_regressor_steps"])
            one_cam = run.overrides.get("policy.single_camera") == "true"
            per_s2 = ONE_CAMERA_REGRESSOR_STEPS_PER_S2 if one_cam else REGRESSOR_STEPS_PER_S2
            assert warm == per_s2 * (run.steps - warm) > 0, name
    # Every run starts from a run planned before it, at a step that run saves a checkpoint at.
    order = [r.name for r in runs]
    for r in runs:
        if r.init is not None:
            assert order.index(r.init) < order.index(r.name)
            if r.init_step is not None:
                assert r.init_step % b.save_freq == 0 and r.init_step <= by_name[r.init].steps
    assert set(evaluate) >= {
        "reference",
        "mixing",
        "wrist_only",
        "affine",
        "lpaf_mlp",
        "lpaf_mixer",
        "lpaf_warp",
        "lpaf_warp_mix",
        "none_ft",
        "mixing_cont",
    }
    # The controls start where the fusion chains start (the reference run's stage-1 checkpoint); warp on mixing
    # starts from the mixing run at the same step.
    s2 = by_name["lpaf_warp_s2"]
    for control in ("none_ft_s3", "mixing_cont"):
        assert (by_name[control].init, by_name[control].init_step) == (s2.init, s2.init_step)
    assert by_name["none_ft_s3"].overrides["policy.fusion_type"] == "none"
    assert by_name["mixing_cont"].overrides["policy.view_mixing"] == "true"
    assert (by_name["lpaf_warp_mix_s2"].init, by_name["lpaf_warp_mix_s2"].init_step) == (
        "mixing",
        s2.init_step,
    )


def test_misaligned_stage1_checkpoint_is_rejected():
    b = Budget(
        episodes=1,
        probe_episodes=1,
        steps=100,
        stage_split=(0.5, 0.2, 0.3),
        batch_size=2,
        sweep_step_deg=90,
        sweep_episodes=1,
        save_freq=30,
    )
    with pytest.raises(ValueError, match="multiple of save_freq"):
        plan_runs(b, ablations=False)


@pytest.mark.slow
def test_smoke_budget_end_to_end_and_idempotent(tmp_path):
    """The smoke budget through the parts of the headline (record, train, offline error, heatmaps, the orbit
    sweep, report, publish, ship), for the baseline, the paper's fusion and ours. The other fusion types train
    through the same chain, multi-view mixing is a stage-1 run with one more flag (its training:
    tests/test_policy_training.py), and the camera-move parts are the same lpaf-sweep with --remount.*
    (tests/test_sweep_moves.py); leaving them out keeps the suite inside its time budget."""
    out = tmp_path / "repro"
    labels = ["reference", "lpaf_mlp", "lpaf_rect"]
    cmd = [
        str(Path(sys.executable).parent / "lpaf-reproduce"),
        "--task=buttons3d",
        "--budget=smoke",
        f"--output-dir={out}",
        f"--policies={','.join(labels)}",
        "--parts=record,train,offline,heatmap,sweep,report",
        "--device=cpu",
    ]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["policies"]) == labels
    assert summary["landmark"] is True and " --landmark" in summary["command"]  # the default scene, named
    timings = summary["timings_s"]
    # The smoke budget loads its frames in the training process (no worker process to start per run).
    assert "--num_workers=0" in (out / "logs" / "train_reference.log").read_text().splitlines()[0]
    assert {"record", "offline", "sweep"} <= set(timings) and all(
        f"train/{r}" in timings for r in ("reference", "lpaf_mlp_s3", "lpaf_rect_s3")
    )
    # The paired-view offline error: every policy at every probe azimuth, finite, on the same frames.
    offline = json.loads((out / "offline" / "offline_error.json").read_text())
    azimuths = {"-90", "0", "90"}
    for label in labels:
        per_az = offline["results"][label]
        assert set(per_az) == azimuths
        assert all(math.isfinite(r["mean"]) and r["mean"] >= 0 for r in per_az.values())
        assert len({r["frames"] for r in per_az.values()}) == 1
    # A fusion policy is not the reference policy: stages 2-3 changed its predictions.
    assert offline["results"]["lpaf_mlp"] != offline["results"]["reference"]
    assert (out / "offline" / "offline_error.png").stat().st_size > 0
    assert (out / "sweep" / "success_vs_azimuth.png").stat().st_size > 0
    report = (out / "results.md").read_text()
    assert "### Success rate (pooled episodes" in report and "| lpaf_rect |" in report
    # Heatmaps of the fusion policies on a held-out frame, at the sweep's +-90 views.
    for label in ("lpaf_mlp",):
        heat = json.loads((out / "heatmap" / label / "heatmap.json").read_text())
        assert heat["frames"][0]["frame"] == 0
        assert set(heat["frames"][0]["streams"]) == {
            "observation.images.global_m90",
            "observation.images.global_p90",
        }

    # Re-running does no work twice: no new training, recording or sweep rollouts. It publishes the results.
    logs_before = {p.name: p.stat().st_size for p in (out / "logs").iterdir()}
    readme = tmp_path / "README.md"
    other = "<!-- RESULTS:other_run:START -->\nkept\n<!-- RESULTS:other_run:END -->\n"
    readme.write_text(
        f"# title\n<!-- RESULTS:results:START -->\nold\n<!-- RESULTS:results:END -->\n{other}tail\n"
    )
    ship_dir = tmp_path / "checkpoints"
    publish = [
        f"--publish={tmp_path / 'results'}",
        f"--readme={readme}",
        f"--ship={ship_dir}",
        "--ship-policies=reference,lpaf_rect",
    ]
    proc = subprocess.run(cmd + publish, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    text = readme.read_text()
    assert "old" not in text and text.startswith("# title\n") and text.endswith(f"{other}tail\n")
    assert "| lpaf_mlp |" in text and "](results/success_vs_azimuth.png)" in text
    for name in (
        "summary.json",
        "results.csv",
        "success_vs_azimuth.png",
        "heatmap_lpaf_mlp_frame_000000.png",
    ):
        assert (tmp_path / "results" / name).stat().st_size > 0
        if name.endswith(".png"):
            assert f"](results/{name})" in text
    assert "lerobot-train" not in proc.stdout and "lpaf-record" not in proc.stdout
    assert "lpaf-sweep" not in proc.stdout and "lpaf-offline-error" not in proc.stdout
    train_logs = {n: s for n, s in logs_before.items() if n.startswith(("train_", "record_"))}
    assert train_logs and all((out / "logs" / n).stat().st_size == s for n, s in train_logs.items())

    # Shipped checkpoints: a card naming the command and commits, and a regression sample the current code meets.
    from lerobot_lpaf.tools.experiments.ship import SAMPLE_FILE, load_sample, predict_sample

    runs = json.loads((out / "summary.json").read_text())["runs"]
    assert runs["train/reference"]["dirty"] in (True, False) and len(runs["train/reference"]["commit"]) == 40
    for label, final in (("reference", "reference"), ("lpaf_rect", "lpaf_rect_s3")):
        shipped = ship_dir / label
        card = (shipped / "README.md").read_text()
        assert "Trained by `lpaf-reproduce --task buttons3d --budget smoke" in card and "--ship=" in card
        assert "--env.type=buttons3d --env.landmark=true" in card  # evaluated on the scene it was trained on
        assert f"| {final} | {runs[f'train/{final}']['commit']} |" in card
        sample, expected = load_sample(shipped / SAMPLE_FILE)
        torch.testing.assert_close(predict_sample(shipped, sample), expected)


def test_ablation_subsets_plan_only_what_is_asked():
    b = BUDGETS["full"]
    _, main = plan_runs(b, ablations=set())
    _, some = plan_runs(b, ablations={"mse", "frozen"})
    assert set(some) - set(main) == {"lpaf_mlp_mse", "lpaf_mlp_frozen"}
    runs, every = plan_runs(b, ablations=True, stage1_lr=3e-4)
    assert {"lpaf_mlp_onepass", "reference_nowrist", "lpaf_mlp_nowrist", "lpaf_mlp_s3lr"} <= set(every)
    s3lr = next(
        r for r in runs if r.name == every["lpaf_mlp_s3lr"]
    )  # stage 3 from lpaf_mlp's stage 2, lr 3e-4
    assert (s3lr.stage, s3lr.init, s3lr.overrides) == (
        "stage3_joint",
        "lpaf_mlp_s2",
        {"policy.optimizer_lr": "0.0003"},
    )
    # The warp ablations: the paper's three on lpaf_warp's chain, and no synthetic views in stages 2 and 3.
    runs, warp = plan_runs(b, ablations={"warp_mse", "warp_frozen", "warp_noaug"})
    assert set(warp) - set(main) == {"lpaf_warp_mse", "lpaf_warp_frozen", "lpaf_warp_noaug"}
    by_name = {r.name: r for r in runs}
    assert by_name["lpaf_warp_mse_s2"].overrides["policy.fusion_type"] == "warp"
    assert by_name["lpaf_warp_mse_s2"].overrides["policy.alignment_loss"] == "mse"
    assert (by_name["lpaf_warp_frozen_s3"].init, by_name["lpaf_warp_frozen_s3"].overrides) == (
        "lpaf_warp_s2",
        {"policy.freeze_policy": "true"},
    )
    noaug = {"policy.fusion_pose_augment_deg": "0"}
    assert noaug.items() <= by_name["lpaf_warp_noaug_s2"].overrides.items()
    assert by_name["lpaf_warp_noaug_s3"].overrides == noaug
    with pytest.raises(ValueError, match=r"unknown ablations \['wrist'\]"):
        plan_runs(b, ablations={"wrist"})


def test_stage_lr_reads_the_task_config(tmp_path, monkeypatch):
    from lerobot_lpaf.tools.experiments import plan as plan

    assert plan.stage_lr("buttons3d", "stage1_action") == 1e-3
    assert plan.stage_lr("buttons3d", "stage3_joint") == 1e-4
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "stage1_action.json").write_text('{"policy": {}}')
    monkeypatch.setattr(plan, "CONFIGS_DIR", tmp_path)
    with pytest.raises(ValueError, match="expected a JSON train config with policy.optimizer_lr"):
        plan.stage_lr("t", "stage1_action")


def test_ablation_table_pools_each_variant_over_azimuths():
    from lerobot_lpaf.tools.experiments.report import ablation_tables

    def entry(label, az, k):
        return {"label": label, "azimuth_deg": az, "n_success": k, "n_episodes": 10}

    sweep = {
        "entries": [
            entry("lpaf_mlp", 0, 9),
            entry("lpaf_mlp", 90, 3),
            entry("lpaf_mlp_mse", 0, 8),
            entry("lpaf_mlp_mse", 90, 1),
            entry("reference", 0, 10),
        ]
    }
    md = ablation_tables(sweep, ["reference", "lpaf_mlp", "lpaf_mlp_mse"])
    rows = [r for r in md if r.startswith("| alignment loss")]
    assert (
        rows[0].startswith("| alignment loss | cos (lpaf_mlp) | 60.0% [") and "(12/20) | 30.0% [" in rows[0]
    )
    assert rows[1].startswith("| alignment loss | mse | 45.0% [") and rows[1].endswith("(1/10) |")
    assert not any(r.startswith("| wrist camera") for r in md)  # no variant without the wrist was run
    assert ablation_tables(sweep, ["reference", "lpaf_mlp"]) == []


def test_landmark_reaches_the_recorder_and_the_sweep_and_guards_the_data(tmp_path, monkeypatch):
    """The landmark scene is the default and the symmetric table the opt-out; either way the scene is passed to
    lpaf-record and lpaf-sweep explicitly, and data recorded on one scene is not reused for the other."""
    from lerobot_lpaf.tools.experiments import parts as parts

    calls: list[list[str]] = []
    monkeypatch.setattr(parts, "run_cmd", lambda cmd, log: calls.append(cmd))
    b = BUDGETS["smoke"]
    timer = parts.Timer(tmp_path / "timings.json")
    parts.record("buttons3d", b, tmp_path, 0, timer)  # the default: the landmark
    assert len(calls) == 2 and all("--landmark" in c for c in calls)  # training and probe datasets
    parts.sweep(parts.EvalScene("buttons3d", 0), b, {"p": tmp_path / "ckpt"}, tmp_path, timer)
    assert "--env.landmark=true" in calls[-1]
    # The finished datasets were recorded with the landmark: a run without it must not reuse them.
    with pytest.raises(SystemExit, match="setting .landmark. was True, now False"):
        parts.record("buttons3d", b, tmp_path, 0, timer, landmark=False)
    parts.record("buttons3d", b, tmp_path, 0, timer, landmark=True)  # the same as the default: nothing to do
    assert len(calls) == 3
    # Nor may the parts after record train or evaluate on them with the other scene.
    parts.check_recorded_scene(tmp_path, True)
    with pytest.raises(
        SystemExit, match=r"data/train was recorded on the scene with the landmark.*pass --landmark"
    ):
        parts.check_recorded_scene(tmp_path, False)
    calls.clear()
    plain = tmp_path / "plain"
    parts.record("buttons3d", b, plain, 0, timer, landmark=False)
    parts.sweep(parts.EvalScene("buttons3d", 0, landmark=False), b, {"p": tmp_path / "ckpt"}, plain, timer)
    assert len(calls) == 3 and all("--no-landmark" in c and "--landmark" not in c for c in calls[:2])
    assert "--env.landmark=false" in calls[2]
    # A marker from before the landmark existed (no such setting) is the symmetric table.
    for root in (plain / "data" / "train", plain / "data" / "probe"):
        marker = json.loads((root / parts.DONE).read_text())
        del marker["settings"]["landmark"]
        (root / parts.DONE).write_text(json.dumps(marker))
    parts.check_recorded_scene(plain, False)
    with pytest.raises(
        SystemExit,
        match=r"recorded on the symmetric table without the landmark \(--no-landmark\).*pass --no-landmark",
    ):
        parts.check_recorded_scene(plain, True)


def test_image_size_reaches_the_recorder_and_the_evaluation_and_guards_the_data(tmp_path, monkeypatch):
    """--image-size records both datasets at that size (lpaf-record --image-size) and evaluates at it
    (--env.image_size; the training reads it from the data); data recorded at another size is stale for the
    record part and refused by --data-from. Without the flag nothing changes (no flag passed, old markers)."""
    from lerobot_lpaf.tools.experiments import parts as parts
    from lerobot_lpaf.tools.experiments import reproduce

    calls = _fake_tools(monkeypatch)
    out = tmp_path / "px64"
    argv = ["--task=buttons3d", "--budget=smoke", f"--output-dir={out}", "--policies=reference"]
    reproduce.main([*argv, "--image-size=64", "--parts=record,sweep,small_moves"])
    records = [c for c in calls if "lpaf-record" in c[0]]
    evals = [c for c in calls if "lpaf-sweep" in c[0]]
    assert len(records) == 2 and all("--image-size=64" in c for c in records)  # training and probe data
    assert len(evals) == 2 and all("--env.image_size=64" in c for c in evals)  # orbit and camera moves
    for name in parts.RECORDINGS:
        assert json.loads((out / "data" / name / parts.DONE).read_text())["settings"]["image_size"] == 64
    # Asked at the default size, the 64-px data is stale, and another folder's 64-px data is refused.
    with pytest.raises(SystemExit, match="setting .image_size. was 64, now None"):
        reproduce.main([*argv, "--parts=record"])
    with pytest.raises(SystemExit, match="data/train image_size: 64 there, None here"):
        reproduce.main(
            [*argv[:2], f"--output-dir={tmp_path / 'seed1'}", f"--data-from={out}", "--parts=train"]
        )
    # Without --image-size: no flag reaches the tools and the markers hold no size (folders recorded before).
    calls.clear()
    plain = tmp_path / "plain"
    reproduce.main([*argv[:2], f"--output-dir={plain}", "--policies=reference", "--parts=record,sweep"])
    assert calls and not any(c.startswith(("--image-size", "--env.image_size")) for cmd in calls for c in cmd)
    assert "image_size" not in json.loads((plain / "data" / "train" / parts.DONE).read_text())["settings"]


def test_pusht3d_gets_its_recipe_and_buttons3d_keeps_the_shared_budget(tmp_path, monkeypatch):
    """``--task pusht3d``: the full budget is pusht3d's own (600 demonstrations, 25000 steps of batch 32, the
    fusion chains from the reference's 20000-step checkpoint), the images 64 px unless --image-size says
    otherwise, and both datasets recorded with the consistent expert (its options in the recording markers
    and on lpaf-record's command line). buttons3d is unchanged."""
    from lerobot_lpaf.tools.experiments import parts as parts
    from lerobot_lpaf.tools.experiments import reproduce
    from lerobot_lpaf.tools.experiments.plan import budget_for, stage_steps

    pusht = reproduce.parse_args(["--task", "pusht3d", "--budget", "full"])
    assert (
        pusht.image_size == 64
        and reproduce.parse_args(["--task", "pusht3d", "--image-size", "96"]).image_size == 96
    )
    assert reproduce.parse_args(["--budget", "full"]).image_size is None
    b = reproduce.budget_of(pusht)
    assert (b.episodes, b.steps, b.batch_size, stage_steps(b).s1) == (600, 25000, 32, 20000)
    assert (
        budget_for("buttons3d", "full") is BUDGETS["full"]
        and budget_for("pusht3d", "small") is BUDGETS["small"]
    )

    expert = {"travel_cost": 0.03, "switch_margin_px": 15.0}
    plan = parts.record_plan("pusht3d", b, 0, image_size=64)
    assert all(settings["expert_options"] == expert for settings in plan.values())
    assert all("expert_options" not in s for s in parts.record_plan("buttons3d", b, 0).values())
    calls = []
    monkeypatch.setattr(parts, "run_cmd", lambda cmd, log: calls.append(cmd))
    parts.record(
        "pusht3d", replace(b, episodes=2, probe_episodes=1), tmp_path, 0, parts.Timer(tmp_path / "t.json")
    )
    assert len(calls) == 2
    for cmd in calls:
        assert "--expert-option=travel_cost=0.03" in cmd and "--expert-option=switch_margin_px=15" in cmd


def test_an_interrupted_recording_is_resumed_with_its_finished_episodes(tmp_path, monkeypatch):
    """A record part killed after two of three episodes keeps them: the next run adds only the missing episode
    (lpaf-record --append --until-episodes, no --seed), at the seed an uninterrupted run would have used, and a
    third run has nothing to record."""
    from lerobot_lpaf.tools.experiments import parts as parts

    b = replace(BUDGETS["smoke"], episodes=3, probe_episodes=1)
    timer = parts.Timer(tmp_path / "timings.json")
    real, calls = parts.run_cmd, []

    def killed_after_two(cmd, log):
        calls.append(cmd)
        if len(calls) == 1:  # the training dataset's first run: two episodes, then a kill
            real([("--until-episodes=2" if c.startswith("--until-episodes") else c) for c in cmd], log)
            raise KeyboardInterrupt
        real(cmd, log)

    monkeypatch.setattr(parts, "run_cmd", killed_after_two)
    out = tmp_path / "run"
    train = out / "data" / "train"
    with pytest.raises(KeyboardInterrupt):
        parts.record("buttons3d", b, out, 0, timer)
    assert not (train / parts.DONE).exists() and "--seed=0" in calls[0]
    parts.record("buttons3d", b, out, 0, timer)
    assert "--append" in calls[1] and not any(c.startswith("--seed") for c in calls[1])
    log = json.loads((train / "meta" / "lpaf_record.json").read_text())
    assert [(e["episode_index"], e["seed"]) for e in log["episodes"]] == [(0, 0), (1, 1), (2, 2)]
    info = json.loads((train / "meta" / "info.json").read_text())
    assert info["total_episodes"] == 3 and info["total_frames"] == sum(e["length"] for e in log["episodes"])
    assert (train / parts.DONE).exists() and (out / "data" / "probe" / parts.DONE).exists()
    n_calls = len(calls)
    parts.record("buttons3d", b, out, 0, timer)
    assert len(calls) == n_calls  # finished: nothing to record


def test_reproduce_cli_scene_flags_folder_and_guard(tmp_path, monkeypatch):
    from lerobot_lpaf.tools.experiments import parts as parts
    from lerobot_lpaf.tools.experiments import reproduce

    assert reproduce.parse_args([]).landmark is True
    assert reproduce.parse_args(["--landmark"]).landmark is True  # older commands
    assert reproduce.parse_args(["--no-landmark"]).landmark is False
    with pytest.raises(SystemExit):
        reproduce.parse_args(["--landmark", "--no-landmark"])
    # The default output folder names the scene, as it did before the landmark became the default.
    assert reproduce.default_output_dir("buttons3d", "full", True) == "runs/buttons3d_landmark_full"
    assert reproduce.default_output_dir("pusht3d", "small", False) == "runs/pusht3d_small"
    # A run of the later parts only, on a folder recorded on the other scene, stops before any work.
    calls: list[list[str]] = []
    monkeypatch.setattr(parts, "run_cmd", lambda cmd, log: calls.append(cmd))
    out = tmp_path / "run"
    parts.record("buttons3d", BUDGETS["smoke"], out, 0, parts.Timer(tmp_path / "t.json"))
    calls.clear()
    with pytest.raises(SystemExit, match="recorded on the scene with the landmark"):
        reproduce.main(["--budget=smoke", f"--output-dir={out}", "--parts=sweep", "--no-landmark"])
    assert calls == []


def test_policy_subset_keeps_the_runs_it_starts_from():
    from lerobot_lpaf.tools.experiments.plan import select_policies

    runs, evaluate = plan_runs(BUDGETS["full"], ablations={"frozen"})
    some, ev = select_policies(runs, evaluate, {"lpaf_mlp_frozen", "mixing"})
    assert set(ev) == {"lpaf_mlp_frozen", "mixing"}
    # In plan order: the stage-1 reference run and lpaf_mlp's stage 2 come along, nothing else.
    assert [r.name for r in some] == ["reference", "mixing", "lpaf_mlp_s2", "lpaf_mlp_frozen_s3"]
    assert select_policies(runs, evaluate, None) == (runs, evaluate)
    with pytest.raises(ValueError, match=r"unknown policies \['lpaf'\]"):
        select_policies(runs, evaluate, {"lpaf"})


def test_finished_parts_record_their_code_and_stale_ones_are_refused_rerun_or_reused(tmp_path, monkeypatch):
    """A finished part's marker records commit, dirty flag and code fingerprint; a later run with other settings
    or other code refuses it (saying why), re-runs it or reuses it, as --stale asks."""
    from lerobot_lpaf.tools.experiments import provenance
    from lerobot_lpaf.tools.experiments.parts import finished

    marker = tmp_path / "run" / "LPAF_DONE.json"
    marker.parent.mkdir()
    settings = {"steps": 10, "seed": 0}
    marker.write_text(json.dumps(provenance.record_for("train", settings)))
    recorded = json.loads(marker.read_text())["code"]
    assert len(recorded["commit"]) == 40 and isinstance(recorded["dirty"], bool)
    assert finished(marker, "train", settings, "refuse")

    with pytest.raises(SystemExit, match=r"setting 'steps' was 10, now 20.*--stale=rerun"):
        finished(marker, "train", {**settings, "steps": 20}, "refuse")
    assert not finished(marker, "train", {**settings, "steps": 20}, "rerun")
    assert finished(marker, "train", {**settings, "steps": 20}, "reuse")

    monkeypatch.setattr(provenance, "fingerprint", lambda part: "0" * 16)  # the policy code changed
    with pytest.raises(SystemExit, match="the code it depends on changed"):
        finished(marker, "train", settings, "refuse")
    legacy = tmp_path / "old" / "LPAF_DONE.json"  # a marker written before provenance was recorded
    legacy.parent.mkdir()
    legacy.write_text(json.dumps({"name": "reference", "steps": 10}))
    with pytest.raises(SystemExit, match="made before provenance was recorded"):
        finished(legacy, "train", settings, "refuse")


def test_fingerprint_follows_the_part_sources_only():
    from lerobot_lpaf.tools.experiments import provenance

    assert provenance.fingerprint("train") == provenance.fingerprint("train")
    assert provenance.fingerprint("train") != provenance.fingerprint("record")
    sources = {
        p.relative_to(provenance.REPO_ROOT).as_posix()
        for pattern in provenance.PART_SOURCES["train"]
        for p in provenance.REPO_ROOT.glob(pattern)
    }
    assert (
        "lerobot_lpaf/policy/modeling_lpaf.py" in sources
        and "configs/buttons3d/stage1_action.json" in sources
    )
    assert "README.md" not in sources


def test_report_covers_the_parts_that_ran_and_the_camera_moves(tmp_path):
    """No offline part: the report still comes out and names it; remount results land in summary.json."""
    from lerobot_lpaf.tools.experiments.report import report

    published = json.loads(
        (
            Path(__file__).resolve().parents[1] / "examples/results/buttons3d_landmark_full/summary.json"
        ).read_text()
    )
    entries = [e for e in published["sweep"]["entries"] if e["label"] in ("reference", "mixing")]
    (tmp_path / "sweep").mkdir()
    (tmp_path / "sweep" / "results.json").write_text(
        json.dumps({"format": "lpaf-sweep/1", "entries": entries})
    )
    (tmp_path / "remount").mkdir()
    remounts = [
        {"key": "a", "label": "reference", "n_success": 3, "n_episodes": 10},
        {"key": "b", "label": "reference", "n_success": 2, "n_episodes": 10},
        {"key": "c", "label": "mixing", "n_success": 12, "n_episodes": 20},
    ]
    (tmp_path / "remount" / "remounts.json").write_text(json.dumps({"format": "x", "entries": remounts}))
    code = {"commit": "a" * 40, "dirty": False, "lerobot": "0.7.1", "fingerprint": "f"}
    for part in ("sweep", "remount"):
        (tmp_path / part / "LPAF_DONE.json").write_text(json.dumps({"settings": {"seed": 9}, "code": code}))
    (tmp_path / "timings.json").write_text("{}")
    md = report("buttons3d", "full", tmp_path, {"reference": "reference", "mixing": "mixing"}, 0).read_text()
    summary = json.loads((tmp_path / "summary.json").read_text())
    # The scene is named whatever the default: the landmark (the default) ...
    assert summary["landmark"] is True and " --landmark" in summary["command"]
    assert f"`{summary['command']}`" in md
    missing = ["offline", "small_moves", "appearance", "appearance_remount"]
    assert summary["missing_parts"] == missing and summary["offline"] is None
    assert summary["remount"]["reference"]["n"] == 20 and summary["remount"]["reference"]["success"] == 0.25
    assert summary["remount"]["mixing"]["success"] == 0.6
    # Every evaluation part that finished is listed with its commit, the camera moves as well as the sweep.
    assert {k: v["commit"] for k, v in summary["runs"].items()} == {"sweep": "a" * 40, "remount": "a" * 40}
    assert (
        "Not in this report (their outputs are missing): offline, small_moves, appearance, appearance_remount."
        in md
    )
    assert "| reference | 25.0% [" in md and "(5/20) |" in md and "Paired-view offline error" not in md
    # ... or the symmetric table.
    report("buttons3d", "full", tmp_path, {"reference": "reference"}, 0, landmark=False)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["landmark"] is False and summary["command"].endswith("--seed 0 --no-landmark")


def test_every_console_script_resolves_to_a_main_in_its_job_package():
    """Each [project.scripts] entry points at a ``main`` of a module under lerobot_lpaf.tools.<job>/."""
    import importlib
    import tomllib

    scripts = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert set(scripts) >= {"lpaf-record", "lpaf-sweep", "lpaf-reproduce", "lpaf-combine"}
    for name, target in scripts.items():
        module, func = target.split(":")
        assert module.split(".")[2] in {"record", "evaluate", "experiments"}, (name, module)
        assert callable(getattr(importlib.import_module(module), func)), name


def test_a_sweep_with_more_policies_evaluates_only_the_new_cells(tmp_path, monkeypatch):
    """Adding a policy to a finished sweep runs lpaf-sweep again without --force (its finished cells stay)."""
    from lerobot_lpaf.tools.experiments import parts as experiment_parts

    calls: list[list[str]] = []
    monkeypatch.setattr(experiment_parts, "run_cmd", lambda cmd, log: calls.append(cmd))
    b, timer = BUDGETS["smoke"], experiment_parts.Timer(tmp_path / "timings.json")
    experiment_parts.sweep(
        experiment_parts.EvalScene("buttons3d", 0), b, {"a": tmp_path / "a"}, tmp_path, timer
    )
    experiment_parts.sweep(
        experiment_parts.EvalScene("buttons3d", 0), b, {"a": tmp_path / "a"}, tmp_path, timer
    )
    assert len(calls) == 1  # finished: nothing to do
    experiment_parts.sweep(
        experiment_parts.EvalScene("buttons3d", 0),
        b,
        {"a": tmp_path / "a", "b": tmp_path / "b"},
        tmp_path,
        timer,
    )
    assert len(calls) == 2 and "--force" not in calls[-1] and "--labels=a,b" in calls[-1]
    with pytest.raises(SystemExit, match="setting 'episodes'"):  # any other change is still stale
        experiment_parts.sweep(
            experiment_parts.EvalScene("buttons3d", 0),
            replace(b, sweep_episodes=3),
            {"a": tmp_path / "a"},
            tmp_path,
            timer,
        )


# ----------------------------------------------------------------------------------------------------------
# Several training seeds: --data-from (shared recorded data) and --eval-seed (shared evaluation layouts)
# ----------------------------------------------------------------------------------------------------------


def _fake_tools(monkeypatch) -> list[list[str]]:
    """Every console tool the parts would run is recorded, not run (the parts still write their markers)."""
    from lerobot_lpaf.tools.experiments import parts as parts

    calls: list[list[str]] = []
    monkeypatch.setattr(parts, "run_cmd", lambda cmd, log: calls.append(cmd))
    return calls


def test_data_from_trains_on_another_folders_data_without_recording(tmp_path, monkeypatch):
    from lerobot_lpaf.tools.experiments import parts as parts
    from lerobot_lpaf.tools.experiments import reproduce

    calls = _fake_tools(monkeypatch)
    seed0 = tmp_path / "seed0"
    parts.record("buttons3d", BUDGETS["smoke"], seed0, 0, parts.Timer(tmp_path / "t.json"))
    calls.clear()
    seed1 = tmp_path / "seed1"
    argv = ["--budget=smoke", "--seed=1", f"--output-dir={seed1}", "--policies=reference"]
    reproduce.main([*argv, f"--data-from={seed0}", "--parts=record,train,report"])

    assert not any("lpaf-record" in c[0] for c in calls)  # nothing recorded
    (train_cmd,) = calls
    assert f"--dataset.root={seed0 / 'data' / 'train'}" in train_cmd and "--seed=1" in train_cmd
    assert not (seed1 / "data" / "train").exists()
    # The training run's recorded dataset settings are the shared recording's (seed 0).
    shared = json.loads((seed0 / "data" / "train" / "LPAF_DONE.json").read_text())
    marker = json.loads((seed1 / "train" / "reference" / "LPAF_DONE.json").read_text())
    assert marker["settings"]["dataset"] == shared["settings"] and shared["settings"]["seed"] == 0
    summary = json.loads((seed1 / "summary.json").read_text())
    runs = summary["runs"]
    assert runs["data/train"]["from"] == str(seed0) and runs["data/train"]["settings"]["seed"] == 0
    assert runs["data/probe"]["settings"]["seed"] == 100_000
    assert runs["data/train"]["commit"] == shared["code"]["commit"]
    assert summary["data_from"] == str(seed0) and f"--data-from {seed0}" in summary["command"]
    md = (seed1 / "results.md").read_text()
    assert f"Data shared from `{seed0}` (`--data-from`): recorded there with seed 0 (probe seed 100000" in md

    # Again: nothing to do. Without --data-from, a part that reads the data refuses (it would train elsewhere).
    reproduce.main([*argv, f"--data-from={seed0}", "--parts=record,train"])
    assert len(calls) == 1
    with pytest.raises(SystemExit, match="trains on the data of .*seed0.*pass --data-from again"):
        reproduce.main([*argv, "--parts=train"])
    reproduce.main([*argv, "--parts=report"])  # the report still names the shared data
    assert json.loads((seed1 / "summary.json").read_text())["runs"]["data/train"]["from"] == str(seed0)


def test_data_from_refuses_unfinished_or_differently_recorded_data(tmp_path, monkeypatch):
    from lerobot_lpaf.tools.experiments import parts as parts
    from lerobot_lpaf.tools.experiments import provenance

    _fake_tools(monkeypatch)
    b, timer = BUDGETS["smoke"], parts.Timer(tmp_path / "t.json")
    with pytest.raises(SystemExit, match=r"data/train is not a finished recording \(no LPAF_DONE.json\)"):
        parts.shared_data(tmp_path / "empty", "buttons3d", b, tmp_path / "out", False)
    landmark = tmp_path / "landmark"
    parts.record("buttons3d", b, landmark, 0, timer, landmark=True)
    with pytest.raises(SystemExit) as err:
        parts.shared_data(landmark, "buttons3d", replace(b, episodes=6), tmp_path / "out", False)
    text = str(err.value)
    assert "its recorded data is not what this run would record" in text
    assert (
        "data/train episodes: 4 there, 6 here" in text
        and "data/train landmark: True there, False here" in text
    )
    assert "data/probe landmark: True there, False here" in text and "seed" not in text.split("differ)")[1]
    assert "drop --data-from to record this run's own data" in text
    assert not (tmp_path / "out" / "data" / parts.SHARED_DATA).exists()
    # Another sweep step: the probe's azimuths differ.
    with pytest.raises(SystemExit, match=r"data/probe aux_azimuths: '-90,90' there, '-90,-45,45,90' here"):
        parts.shared_data(landmark, "buttons3d", replace(b, sweep_step_deg=45), tmp_path / "out", True)
    with pytest.raises(SystemExit, match="this run's own output folder"):
        parts.shared_data(landmark, "buttons3d", b, landmark, True)
    # The recording code changed since: refused unless --stale=reuse (it is read-only from here).
    monkeypatch.setattr(provenance, "fingerprint", lambda part: "0" * 16)
    with pytest.raises(SystemExit, match="stale: the code it depends on changed.*read-only from here"):
        parts.shared_data(landmark, "buttons3d", b, tmp_path / "out", True)
    data, probe = parts.shared_data(landmark, "buttons3d", b, tmp_path / "out", True, stale="reuse")
    assert (data, probe) == (landmark / "data" / "train", landmark / "data" / "probe")
    # A marker of the first format (settings at the top, no task, no code state): read with the dataset's own
    # task, and stale (its code is unrecorded), so it is used only with --stale=reuse.
    monkeypatch.undo()
    _fake_tools(monkeypatch)
    for name in ("train", "probe"):
        root = landmark / "data" / name
        settings = json.loads((root / parts.DONE).read_text())["settings"]
        (root / parts.DONE).write_text(json.dumps({k: v for k, v in settings.items() if k != "task"}))
        (root / "meta").mkdir(exist_ok=True)
        (root / "meta" / "lpaf_record.json").write_text(json.dumps({"settings": {"task": "buttons3d"}}))
    with pytest.raises(
        SystemExit, match="stale: the code it depends on changed \\(made at commit unrecorded"
    ):
        parts.shared_data(landmark, "buttons3d", b, tmp_path / "out", True)
    parts.shared_data(landmark, "buttons3d", b, tmp_path / "out", True, stale="reuse")
    shared = json.loads((tmp_path / "out" / "data" / parts.SHARED_DATA).read_text())
    assert shared["markers"]["data/train"]["settings"]["task"] == "buttons3d"
    assert shared["markers"]["data/train"]["legacy_marker"] is True


def test_eval_seed_sets_the_evaluation_episodes_and_makes_a_finished_sweep_stale(tmp_path, monkeypatch):
    from lerobot_lpaf.tools.experiments import parts as parts

    calls = _fake_tools(monkeypatch)
    b, timer, paths = BUDGETS["smoke"], parts.Timer(tmp_path / "t.json"), {"p": tmp_path / "ckpt"}

    def seeds() -> list[str]:
        return [a for c in calls for a in c if a.startswith("--seed=")]

    # Default: from the training seed, as before --eval-seed (folders made then stay valid).
    parts.sweep(parts.EvalScene("buttons3d", 3), b, paths, tmp_path / "default", timer)
    for kind in ("remount", "small_moves"):
        parts.moves(parts.EvalScene("buttons3d", 3), kind, 4, paths, tmp_path / "default", timer)
    assert seeds() == ["--seed=200003", "--seed=300003", "--seed=400003"]
    calls.clear()
    parts.sweep(parts.EvalScene("buttons3d", 3, eval_seed=900_000), b, paths, tmp_path / "e", timer)
    for kind in ("remount", "small_moves"):
        parts.moves(parts.EvalScene("buttons3d", 3, eval_seed=900_000), kind, 4, paths, tmp_path / "e", timer)
    assert seeds() == ["--seed=900000", "--seed=1000000", "--seed=1100000"]
    # Another training seed with the same --eval-seed: the same episodes, the finished sweep reused.
    calls.clear()
    parts.sweep(parts.EvalScene("buttons3d", 4, eval_seed=900_000), b, paths, tmp_path / "e", timer)
    assert calls == []
    # A finished sweep evaluated with other episode seeds is stale: refused, or re-run from scratch.
    with pytest.raises(SystemExit, match="setting 'seed' was 200003, now 7"):
        parts.sweep(parts.EvalScene("buttons3d", 3, eval_seed=7), b, paths, tmp_path / "default", timer)
    with pytest.raises(SystemExit, match="setting 'seed' was 300003, now 100007"):
        parts.moves(
            parts.EvalScene("buttons3d", 3, eval_seed=7), "remount", 4, paths, tmp_path / "default", timer
        )
    parts.sweep(
        parts.EvalScene("buttons3d", 3, stale="rerun", eval_seed=7), b, paths, tmp_path / "default", timer
    )
    assert "--seed=7" in calls[-1] and "--force" in calls[-1]


def test_report_names_the_evaluation_seeds_of_eval_seed(tmp_path, monkeypatch):
    from lerobot_lpaf.tools.experiments import reproduce

    calls = _fake_tools(monkeypatch)
    out = tmp_path / "x"
    argv = ["--budget=smoke", "--seed=2", f"--output-dir={out}", "--policies=reference", "--eval-seed=900000"]
    reproduce.main([*argv, "--parts=sweep,remount,report"])
    assert [a for c in calls for a in c if a.startswith("--seed=")] == ["--seed=900000", "--seed=1000000"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["eval_seed"] == 900_000 and summary["eval_seeds"] == {
        "sweep": 900_000,
        "remount": 1_000_000,
    }
    assert summary["command"].endswith("--eval-seed 900000") and summary["data_from"] is None
    md = (out / "results.md").read_text()
    assert "episodes per viewpoint (seeds 900000+)" in md
    assert "Evaluation episode seeds (layouts, set by --eval-seed): sweep 900000+, remount 1000000+." in md


def test_help_documents_data_from_and_eval_seed(capsys):
    from lerobot_lpaf.tools.experiments import reproduce

    with pytest.raises(SystemExit) as done:
        reproduce.parse_args(["--help"])
    assert done.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--data-from DIR" in text and "read-only, recorded with DIR's seed" in text
    assert "--eval-seed E" in text and "E+i" in text and "remount E+100000+i" in text
    assert "small_moves E+200000+i" in text and "Default: --seed + 200000" in text


def test_base_act_compares_act_with_and_without_the_adapter_at_equal_steps(tmp_path, monkeypatch):
    """--base act: ACT on the reference view, lpaf_adapter (rectify) and mixing continued, both wrapping the
    reference run's stage-1 checkpoint; every policy the budget's steps; --batch-size reaches every run."""
    from lerobot_lpaf.tools.experiments import parts as parts
    from lerobot_lpaf.tools.experiments import reproduce
    from lerobot_lpaf.tools.experiments.plan import plan_adapter_runs, run_chain

    b = BUDGETS["small"]
    runs, evaluate = plan_adapter_runs(b, "act", base_lr=3e-4)
    assert list(evaluate) == [
        "act_reference",
        "act_mixing_cont",
        "act_lpaf_rect",
        "act_reference_aug",
        "act_lpaf_rect_1cam",
    ]
    by_name = {r.name: r for r in runs}
    s1 = round(b.steps * b.stage_split[0])
    for label, final in evaluate.items():
        chain = run_chain(runs, final)
        first = by_name[chain[0]]
        starts = [by_name[n].init_step for n in chain[1:2]]
        assert sum(by_name[n].steps for n in chain[1:]) + (starts[0] if starts else first.steps) == b.steps, (
            label
        )
    for name in ("act_mixing_cont", "act_lpaf_rect_s2", "act_reference_aug", "act_lpaf_rect_1cam_s2"):
        run = by_name[name]
        assert (run.init, run.init_step, run.init_flag) == ("act_reference", s1, "policy.base_policy_path")
    for name in ("act_mixing_cont", "act_reference_aug"):
        assert by_name[name].overrides["policy.fusion_type"] == "none"
        assert by_name[name].overrides["policy.training_stage"] == "joint"
        assert by_name[name].overrides["policy.optimizer_lr"] == "0.0003"  # the base_lr given
    # The augmentation control: the reference view alone, with lpaf's augmentation (AUGMENTATION).
    aug = by_name["act_reference_aug"].overrides
    assert aug["policy.reference_pair_prob"] == "1.0" and "policy.view_mixing" not in aug
    assert (aug["policy.global_view_augment"], aug["policy.photometric_augment"]) == ("0.5", "1.0")
    assert by_name["act_lpaf_rect_s2"].overrides["policy.fusion_type"] == "rectify"
    assert by_name["act_lpaf_rect_1cam_s2"].overrides["policy.fusion_type"] == "rectify"
    for name in ("act_lpaf_rect_1cam_s2", "act_lpaf_rect_1cam_s3"):
        assert by_name[name].overrides["policy.single_camera"] == "true"
    assert "policy.single_camera" not in by_name["act_lpaf_rect_s2"].overrides
    for name in ("act_lpaf_rect_s3", "act_lpaf_rect_1cam_s3"):
        assert by_name[name].init_flag == "policy.path"
    with pytest.raises(ValueError, match="expected one of"):
        plan_adapter_runs(b, "vqbet", base_lr=1e-4)

    calls = _fake_tools(monkeypatch)
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match="act has no instruction input.*--target-color red"):
        reproduce.main(["--budget=smoke", "--base=act", "--parts=train"])
    argv = ["--budget=smoke", "--base=act", "--target-color=red", "--batch-size=4"]
    reproduce.main([*argv, "--parts=record,train,heatmap"])
    out = (
        Path("runs") / "buttons3d_act_landmark_smoke"
    )  # the default folder, relative to the working directory
    train_cmds = {
        next(a for a in c if a.startswith("--job_name=")): c for c in calls if "lerobot-train" in c[0]
    }
    assert set(train_cmds) == {f"--job_name={r.name}" for r in runs}
    assert all("--batch_size=4" in c for c in train_cmds.values())
    ref_ckpt = parts.checkpoint_dir(out, "act_reference", 10)
    assert f"--policy.base_policy_path={ref_ckpt}" in train_cmds["--job_name=act_lpaf_rect_s2"]
    assert any(
        a.endswith("configs/buttons3d/act_reference.json") for a in train_cmds["--job_name=act_reference"]
    )
    assert not any("lpaf-heatmap" in c[0] for c in calls)
    records = [c for c in calls if "lpaf-record" in c[0]]
    assert len(records) == 2 and all("--target-color=red" in c for c in records)
    # The sweep evaluates the same task: the named button is passed to the env.
    calls.clear()
    reproduce.main([*argv, "--parts=sweep"])
    (sweep_cmd,) = calls
    assert "--env.target_color=red" in sweep_cmd and f"--labels={','.join(evaluate)}" in sweep_cmd
    assert json.loads((out / "sweep" / "LPAF_DONE.json").read_text())["settings"]["target_color"] == "red"
    # --steps sets every policy's total (stage 1 still ends at one of the reference run's checkpoints).
    b = reproduce.budget_of(reproduce.parse_args(["--budget=full", "--steps=12000", "--batch-size=16"]))
    assert (b.steps, b.batch_size, b.save_freq) == (12000, 16, BUDGETS["full"].save_freq)
    with pytest.raises(SystemExit, match="multiple of save_freq"):
        reproduce.main(["--budget=full", "--steps=1000", "--parts=train"])
    with pytest.raises(SystemExit, match="--ablations are those of the lpaf policies"):
        reproduce.main([*argv, "--ablations=mse", "--parts=train"])


def test_pusht3d_report_gives_mean_max_coverage_per_azimuth():
    """Coverage = max reward x 0.95 per episode (the reward is coverage / 0.95 capped at 1), averaged per azimuth
    and over all azimuths weighted by episodes."""
    from lerobot_lpaf.tools.experiments.report import summary_tables

    def entry(label, az, reward, n):
        return {
            "label": label,
            "azimuth_deg": az,
            "n_success": 0,
            "n_episodes": n,
            "success_rate": 0.0,
            "mean_max_reward": reward,
        }

    sweep = {"entries": [entry("a", 0, 0.8, 10), entry("a", 30, 0.4, 30), entry("b", 0, 0.2, 10)]}
    md = "\n".join(summary_tables(sweep, None, ["a", "b"], coverage=True, untouched=0.0257))
    assert "### Mean max goal coverage per azimuth" in md
    assert "| a | 0.475 | 0.760 | 0.380 |" in md  # (0.76 x 10 + 0.38 x 30) / 40
    assert "| b | 0.190 | 0.190 | - |" in md
    assert "| block untouched (where it starts) | 0.026 | - | - |" in md
    assert "coverage" not in "\n".join(summary_tables(sweep, None, ["a"]))


def test_augmentation_controls_and_one_camera_mode_are_planned_with_their_options():
    """reference_aug / mixing_aug: stage 1 with the global-view augmentation (mixing_aug also mixing);
    lpaf_rect_1cam: rectify's stages 2 and 3 in one-camera mode, from the reference run's stage-1 checkpoint."""
    from lerobot_lpaf.tools.experiments.plan import AUGMENTATION, plan_runs, run_chain

    runs, evaluate = plan_runs(BUDGETS["smoke"], ablations=False)
    by_name = {r.name: r for r in runs}
    ref_aug, mix_aug = by_name[evaluate["reference_aug"]], by_name[evaluate["mixing_aug"]]
    assert ref_aug.stage == mix_aug.stage == "stage1_action" and ref_aug.init is None
    assert ref_aug.overrides == AUGMENTATION and float(AUGMENTATION["policy.global_view_augment"]) > 0
    assert mix_aug.overrides == {"policy.view_mixing": "true", **AUGMENTATION}
    assert ref_aug.steps == by_name["reference"].steps
    chain = run_chain(runs, evaluate["lpaf_rect_1cam"])
    assert chain == ["reference", "lpaf_rect_1cam_s2", "lpaf_rect_1cam_s3"]
    for name in chain[1:]:
        assert by_name[name].overrides["policy.single_camera"] == "true"
    assert by_name["lpaf_rect_1cam_s2"].overrides["policy.fusion_type"] == "rectify"


def test_appearance_parts_draw_the_look_per_episode_on_fresh_layouts(tmp_path, monkeypatch):
    """appearance (reference pose) and appearance_remount (random remounts) pass the appearance ranges to
    lpaf-sweep, on episode seeds no other part uses, and the marker records the appearance."""
    from lerobot_lpaf.tools.experiments import parts
    from lerobot_lpaf.tools.experiments.plan import APPEARANCE_SET, EVAL_SEED_OFFSET, MOVE_SETS

    calls: list[list[str]] = []
    monkeypatch.setattr(parts, "run_cmd", lambda cmd, log: calls.append(cmd))
    timer = parts.Timer(tmp_path / "timings.json")
    scene = parts.EvalScene("buttons3d", 0, eval_seed=900_000)
    for kind in ("appearance", "appearance_remount", "remount"):
        parts.moves(scene, kind, 4, {"p": tmp_path / "ckpt"}, tmp_path, timer)
    looks = [c for c in calls if f"--appearance={APPEARANCE_SET}" in c]
    assert len(looks) == 2 and f"--appearance={APPEARANCE_SET}" not in calls[2]
    assert not any(a.startswith("--remount.azimuth") for a in calls[0])  # the reference pose
    assert {a for a in calls[1] if a.startswith("--remount.")} == {
        a for a in calls[2] if a.startswith("--remount.")
    }
    assert MOVE_SETS["appearance_remount"] == MOVE_SETS["remount"]
    seeds = {int(next(a for a in c if a.startswith("--seed="))[7:]) for c in calls}
    assert len(seeds) == 3 and len(set(EVAL_SEED_OFFSET.values())) == len(EVAL_SEED_OFFSET)
    marker = json.loads((tmp_path / "appearance" / parts.DONE).read_text())
    assert marker["settings"]["appearance"] == APPEARANCE_SET


def test_a_finished_part_with_other_policies_evaluates_the_new_ones_only_when_nothing_else_changed():
    """run_sweep's test of a finished part's settings: policies added, or replaced by others, evaluate the new
    ones (their cells; the store keeps the rest); a label that now names another checkpoint, another setting, or
    policies only left out go through the stale check instead."""
    from lerobot_lpaf.tools.experiments.parts import only_policies_changed

    old = {"policies": {"a": "runs/x/a", "b": "runs/x/b"}, "episodes": 20, "seed": 7}
    assert only_policies_changed(
        old, {**old, "policies": {"a": "runs/x/a", "b": "runs/x/b", "c": "runs/x/c"}}
    )
    assert only_policies_changed(
        old, {**old, "policies": {"c": "runs/x/c"}}
    )  # replaced: the case --stale hid
    assert only_policies_changed(old, {**old, "policies": {"a": "runs/x/a", "c": "runs/x/c"}})
    assert not only_policies_changed(old, {**old, "policies": {"a": "runs/y/a", "c": "runs/x/c"}})
    assert not only_policies_changed(old, {**old, "policies": {"a": "runs/x/a"}})
    assert not only_policies_changed(old, dict(old))
    assert not only_policies_changed(old, {**old, "seed": 8, "policies": {"c": "runs/x/c"}})


def test_metaworld_gets_its_recipe_without_landmark_or_appearance(tmp_path, monkeypatch):
    """``--task metaworld_mv``: its full budget (400 demonstrations, 3000 steps of batch 32, the fusion chains
    from the reference's 2000-step checkpoint), 64 px, the four tasks of its recipe in one dataset and one env
    (``--metaworld-task`` / ``--env.task`` joined by ``+``, within 200 steps), no landmark flag anywhere (and
    ``--no-landmark`` refused), the small moves around its own reference camera (elevation 40), the appearance
    parts skipped (no appearance axis) and not reported missing."""
    from lerobot_lpaf.tools.experiments import parts as parts
    from lerobot_lpaf.tools.experiments import reproduce
    from lerobot_lpaf.tools.experiments.plan import METAWORLD_TASKS, stage_steps

    mw = reproduce.parse_args(["--task", "metaworld_mv", "--budget", "full"])
    assert mw.image_size == 64 and mw.landmark is None
    b = reproduce.budget_of(mw)
    assert (b.episodes, b.steps, b.batch_size, stage_steps(b).s1) == (400, 3000, 32, 2000)
    with pytest.raises(SystemExit):
        reproduce.parse_args(["--task", "metaworld_mv", "--no-landmark"])
    assert reproduce.parse_args([]).landmark is True  # the table tasks keep the landmark by default

    calls = _fake_tools(monkeypatch)
    out = tmp_path / "mw"
    argv = ["--task=metaworld_mv", "--budget=smoke", f"--output-dir={out}", "--policies=reference"]
    reproduce.main([*argv, "--parts=record,train,sweep,small_moves,appearance,appearance_remount,report"])
    tasks = "+".join(METAWORLD_TASKS)
    records = [c for c in calls if "lpaf-record" in c[0]]
    evals = [c for c in calls if "lpaf-sweep" in c[0]]
    assert len(records) == 2 and all(f"--metaworld-task={tasks}" in c for c in records)
    assert len(evals) == 2  # the orbit and the small moves; the appearance parts did not run
    for cmd in records + evals:
        assert not any("landmark" in c for c in cmd), cmd
    for cmd in evals:
        assert (
            f"--env.task={tasks}" in cmd
            and "--env.episode_length=200" in cmd
            and "--env.image_size=64" in cmd
        )
    small = evals[1]
    assert "--remount.elevation=35,45" in small and "--remount.distance=0.855,0.945" in small
    marker = json.loads((out / "small_moves" / parts.DONE).read_text())["settings"]
    assert marker["metaworld_task"] == tasks and marker["episode_length"] == 200
    summary = json.loads((out / "summary.json").read_text())
    assert summary["landmark"] is None and "landmark" not in summary["command"]
    assert not {"appearance", "appearance_remount"} & set(summary["missing_parts"])


def test_ship_samples_and_cards_use_the_experiments_own_scene():
    """--ship's regression sample and model card come from the evaluation scene's flags: metaworld_mv's sample is
    its recipe's first task at episode seed 0 (4-dim state), its card names the tasks and no landmark; buttons3d's
    card names the landmark as before."""
    from lerobot_lpaf.tools.experiments.plan import METAWORLD_TASKS
    from lerobot_lpaf.tools.experiments.ship import render_sample, scene_flags

    mw = render_sample("metaworld_mv", None, 32)
    assert mw["task"] == "Press a button from the top" and tuple(mw["observation.state"].shape) == (4,)
    assert tuple(mw["observation.images.global"].shape) == (32, 32, 3)
    flags = scene_flags("metaworld_mv", None, 64)
    assert f"--env.task={'+'.join(METAWORLD_TASKS)}" in flags and not any("landmark" in f for f in flags)
    assert scene_flags("buttons3d", True, 96) == ["--env.type=buttons3d", "--env.landmark=true"]
