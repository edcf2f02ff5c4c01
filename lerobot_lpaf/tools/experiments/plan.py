"""The plan of ``lpaf-reproduce``'s experiment: budgets, the training runs of every policy, the sweeps' viewpoints.

Nothing here runs anything: :func:`plan_runs` lists the ``lerobot-train`` runs in dependency order and which run
each evaluated policy ends with, :func:`select_policies` keeps a subset, and the constants say which camera
poses the sweep and the camera-move parts evaluate. The parts that carry the plan out live in
:mod:`.experiment_parts`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

from lerobot_lpaf.envs.metaworld.tasks import TASK_SEPARATOR
from lerobot_lpaf.paths import REPO_ROOT

CONFIGS_DIR = REPO_ROOT / "configs"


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
    # lerobot-train's --num_workers; None: the stage config's. The smoke budget loads its few frames in the
    # training process (a worker process costs seconds of start-up per run, more than its 20 steps).
    num_workers: int | None = None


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
        num_workers=0,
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
        # stage 1 trains with photometric jitter: its policy reaches 95% at the reference view between steps 600
        # and 900, so the fusion chain starts at 900 (examples/results/buttons3d_appearance_seed0_s600)
        stage_split=(0.75, 0.2, 0.05),
        batch_size=64,
        sweep_step_deg=10,
        sweep_episodes=50,
        save_freq=300,
    ),
}
# What each budget is for (``--budget``, shown by --help).
BUDGET_ABOUT = {
    "smoke": "minutes, for CI",
    "small": "about 45 minutes on 2 CPU cores",
    "full": "the README numbers (pusht3d: its own recipe, about 2.5 hours per seed on one CPU core)",
}
# A task's own budgets where the shared one does not fit it. pusht3d needs many more, smaller steps and more
# demonstrations than buttons3d's one press: its recipe (examples/docs/pusht3d_diagnosis.md, section 12: the flow
# head of configs/pusht3d, 0.43-0.56 coverage at three seeds) is 600 demonstrations and 25000 steps of batch 32
# for the reference policy; the fusion chains start from its checkpoint at 20000 steps (the step split must end stage 1 at a
# checkpoint).
TASK_BUDGETS = {
    ("pusht3d", "full"): Budget(
        episodes=600,
        probe_episodes=20,
        steps=25000,
        stage_split=(0.8, 0.1, 0.1),
        batch_size=32,
        sweep_step_deg=30,
        sweep_episodes=20,
        save_freq=2500,
    ),
}


# metaworld_mv's full budget (examples/docs/metaworld_feasibility.md, section 6: the reference policy learns its four
# tasks at 64 px from 100 demonstrations each in 3000 steps of batch 32): 400 demonstrations (100 per task), 3000
# steps, the fusion chains from the reference's checkpoint at 2000 steps; the sweep every 30 degrees (+-30 and +-60
# are views no policy trained on; a MetaWorld episode costs about 10 of buttons3d's), 20 episodes each (5 per task).
TASK_BUDGETS[("metaworld_mv", "full")] = Budget(
    episodes=400,
    probe_episodes=20,
    steps=3000,
    stage_split=(2 / 3, 1 / 6, 1 / 6),
    batch_size=32,
    sweep_step_deg=30,
    sweep_episodes=20,
    save_freq=500,
)


def budget_for(task: str, name: str) -> Budget:
    """Budget ``name`` of ``task``: the task's own (:data:`TASK_BUDGETS`) where it has one, else the shared one."""
    return TASK_BUDGETS.get((task, name), BUDGETS[name])


@dataclass(frozen=True)
class TaskRecipe:
    """How ``lpaf-reproduce`` records and evaluates a task where the tools' defaults are not its recipe."""

    image_size: int | None = None  # side of every camera image (None: the recorder's and the env's, 96 px)
    expert_options: tuple[tuple[str, float], ...] = ()  # lpaf-record --expert-option NAME=VALUE
    # metaworld_mv: the MetaWorld tasks of one multi-task dataset and env (lpaf-record --metaworld-task,
    # --env.task: episode seed s runs task s % n), None for the table tasks.
    metaworld_task: str | None = None
    # The evaluation's time limit in env steps (--env.episode_length; None: the env's).
    episode_length: int | None = None


# pusht3d: 64 px (the T is read as well per step as at 96 px, at half the cost) and the more consistent expert
# (a travel-cost tie-break and commitment to the current push, section 7 of examples/docs/pusht3d_diagnosis.md).
# metaworld_mv: the four tasks the reference policy learns at 64 px whose goal is a large visible object and whose
# blind state-only floor is about half the episodes; their experts take 51-90 steps, evaluated within 200
# (examples/docs/metaworld_feasibility.md, section 6).
METAWORLD_TASKS = ("button-press-topdown-v3", "drawer-open-v3", "plate-slide-v3", "window-open-v3")
TASK_RECIPES = {
    "pusht3d": TaskRecipe(image_size=64, expert_options=(("travel_cost", 0.03), ("switch_margin_px", 15.0))),
    "metaworld_mv": TaskRecipe(
        image_size=64, metaworld_task=TASK_SEPARATOR.join(METAWORLD_TASKS), episode_length=200
    ),
}


def task_recipe(task: str) -> TaskRecipe:
    """:data:`TASK_RECIPES`' entry of ``task`` (the tools' defaults when it has none)."""
    return TASK_RECIPES.get(task, TaskRecipe())


def reproduce_tasks() -> dict[str, str]:
    """The env types ``lpaf-reproduce --task`` runs -> what each is: lerobot_lpaf's table tasks and
    ``metaworld_mv`` (the tasks of its recipe). No metaworld import."""
    from lerobot_lpaf.envs.configs import TASKS, first_doc_line
    from lerobot_lpaf.envs.metaworld.config import MetaWorldMVEnvConfig

    about = f"{first_doc_line(MetaWorldMVEnvConfig)} Tasks: {', '.join(METAWORLD_TASKS)}"
    return {**TASKS, "metaworld_mv": about}


@dataclass
class Run:
    """One ``lerobot-train`` invocation: a stage config, where it starts from, CLI overrides, its steps."""

    name: str
    stage: str  # stage1_action | stage2_fusion | stage3_joint (a file in configs/<task>/)
    steps: int
    init: str | None = None  # name of the run whose checkpoint this one starts from
    init_step: int | None = None  # that run's checkpoint step (None = its last)
    overrides: dict[str, str] = field(default_factory=dict)
    # The train option that names the init checkpoint: policy.path (go on training that policy) or
    # policy.base_policy_path (wrap it, a policy of another type, in lpaf_adapter).
    init_flag: str = "policy.path"


# The paper's ablations of lpaf_mlp, then the same ones of lpaf_warp plus its synthetic turned views (``warp_``):
# name (``--ablations``) -> what it changes, shown by ``lpaf-reproduce --help`` (with the policies it adds).
ABLATIONS = {
    "mse": "lpaf_mlp with the mse alignment loss instead of cos (stages 2 and 3)",
    "onepass": "lpaf_mlp with all auxiliary views at once (one-pass view curriculum)",
    "frozen": "lpaf_mlp's stage 3 with the policy frozen (the fusion alone trains)",
    "nowrist": "reference and lpaf_mlp without the wrist camera",
    "s3lr": "lpaf_mlp's stage 3 at stage 1's learning rate (instead of the stage-3 config's, 10x lower)",
    "warp_mse": "mse for lpaf_warp",
    "warp_onepass": "onepass for lpaf_warp",
    "warp_frozen": "frozen for lpaf_warp",
    "warp_noaug": "lpaf_warp without the synthetic turned views for its turn predictor",
}


def stage_lr(task: str, stage: str) -> float:
    """``policy.optimizer_lr`` of ``configs/<task>/<stage>.json``."""
    path = CONFIGS_DIR / task / f"{stage}.json"
    try:
        return float(json.loads(path.read_text())["policy"]["optimizer_lr"])
    except (OSError, KeyError, ValueError) as err:
        raise ValueError(f"{path}: expected a JSON train config with policy.optimizer_lr ({err})") from err


# ----------------------------------------------------------------------------------------------------------
# The training runs
# ----------------------------------------------------------------------------------------------------------


# A rectify chain's stage 2 first trains the corner regressor alone for this many times its fusion steps
# (cheap steps: no encoder pass; the regressor trained with stages 2-3 alone was under-trained:
# examples/results/buttons3d_appearance_rescue_3seeds). These steps train nothing the other policies have.
REGRESSOR_STEPS_PER_S2 = 2
# The one-camera mode's regressor learns every turn from synthetic views of one camera, and beyond 60 degrees only
# the landmark tells a quarter turn of the square table from the reference view: at 2 x it predicts nearly the
# identity at +-90 degrees; at 1500 steps it starts to find the turn (examples/docs/rectify_diagnosis.md, section 3).
ONE_CAMERA_REGRESSOR_STEPS_PER_S2 = 12


@dataclass(frozen=True)
class StageSteps:
    """Gradient steps of stages 1, 2 and 3 of a fusion policy (``s1 + s2 + s3`` = the budget's steps)."""

    s1: int
    s2: int
    s3: int


def stage_steps(b: Budget) -> StageSteps:
    """The budget's steps split into the three stages; stage 1 must end at a checkpoint of the reference run.

    Raises:
        ValueError: stage 1's length is not a multiple of the budget's ``save_freq``.
    """
    s1 = max(1, round(b.steps * b.stage_split[0]))
    s2 = max(1, round(b.steps * b.stage_split[1]))
    s3 = max(1, b.steps - s1 - s2)
    if s1 % b.save_freq:
        raise ValueError(
            f"stage-1 length {s1} must be a multiple of save_freq {b.save_freq}: the fusion policies "
            "start from the reference run's checkpoint at that step"
        )
    return StageSteps(s1, s2, s3)


def chosen_ablations(ablations: bool | set[str] | frozenset[str]) -> set[str]:
    """The ablations to plan: True for all of ``ABLATIONS``, else the given subset (checked)."""
    chosen = set(ABLATIONS) if ablations is True else set(ablations or ())
    unknown = chosen - set(ABLATIONS)
    if unknown:
        raise ValueError(f"unknown ablations {sorted(unknown)}, expected a subset of {list(ABLATIONS)}")
    return chosen


# The kinds of planned policy, each listed apart by ``lpaf-reproduce --help``.
POLICY_KINDS = ("comparison", "control", "ablation", "oracle")


@dataclass
class _Plan:
    """The runs planned so far, in dependency order, {policy label: final run name}, and for each policy what it
    is (``about``, one line for ``lpaf-reproduce --help``) and its kind (one of ``POLICY_KINDS``)."""

    budget: Budget
    steps: StageSteps
    runs: list[Run] = field(default_factory=list)
    evaluate: dict[str, str] = field(default_factory=dict)
    about: dict[str, str] = field(default_factory=dict)
    kind: dict[str, str] = field(default_factory=dict)

    def add(self, label: str, *runs: Run, about: str = "", kind: str = "comparison") -> None:
        """Plan ``runs`` (in order); the policy ``label`` is the last of them. ``about``: what the policy is, in
        one line (every planned policy needs one: ``lpaf-reproduce --help`` lists it, and a test checks)."""
        self.runs += runs
        self.evaluate[label] = runs[-1].name
        self.about[label] = about
        self.kind[label] = kind

    def chain(
        self,
        label: str,
        fusion: str,
        s2_over: dict[str, str] | None = None,
        s3_over: dict[str, str] | None = None,
        stage1: str = "reference",
        about: str = "",
        kind: str = "comparison",
        warmup_per_s2: int = REGRESSOR_STEPS_PER_S2,
    ) -> None:
        """Stages 2 and 3 of a fusion policy on ``stage1``'s checkpoint at the end of stage 1 (``about``,
        ``kind``: as for :meth:`add`). A rectify chain's stage 2 starts with ``warmup_per_s2`` x its fusion steps
        of the corner regressor alone (``fusion_regressor_steps``)."""
        s = self.steps
        warm = warmup_per_s2 * s.s2 if fusion == "rectify" else 0
        # Two curriculum groups (+-45, then +-90): the second joins halfway through stage 2.
        s2 = Run(
            f"{label}_s2",
            "stage2_fusion",
            s.s2 + warm,
            init=stage1,
            init_step=s.s1,
            overrides={
                "policy.fusion_type": fusion,
                **({"policy.fusion_regressor_steps": str(warm)} if warm else {}),
                # every auxiliary group active from a quarter of stage 2 on: the farthest views (the regressor's
                # hardest) get most of stages 2 and 3 (examples/results/buttons3d_appearance_seed0_s600)
                "policy.curriculum_steps_per_view": str(max(1, s.s2 // 4)),
                **(s2_over or {}),
            },
        )
        s3 = Run(f"{label}_s3", "stage3_joint", s.s3, init=s2.name, overrides=dict(s3_over or {}))
        self.add(label, s2, s3, about=about, kind=kind)


# The augmentation of reference_aug and mixing_aug, and of --base's <base>_reference_aug (the FusionFields
# global_view_augment and photometric_augment of lpaf and lpaf_adapter): half of the samples' global images
# replaced by a random homography view, every one photometrically jittered (the jitter is also in the buttons3d
# stage configs of lpaf, so there only the homography views tell the controls apart; ACT's and the adapter's
# configs have none, so <base>_reference_aug differs from <base>_reference by both).
AUGMENTATION = {"policy.global_view_augment": "0.5", "policy.photometric_augment": "1.0"}


def _stage1_policies(plan: _Plan) -> None:
    """The policies trained with the stage-1 config for the whole budget."""
    steps = plan.budget.steps
    plan.add(
        "reference",
        Run("reference", "stage1_action", steps),
        about="stage 1 only, trained for the whole budget (the paper's baseline)",
    )
    plan.add(
        "mixing",
        Run("mixing", "stage1_action", steps, overrides={"policy.view_mixing": "true"}),
        about="no fusion, action loss on a random global stream per sample (multi-view data mixing)",
    )
    # The augmentation controls: the same, trained with random homography views of the global image (the family
    # of rectify's synthetic views) and photometric jitter, on the fly, the wrist camera untouched.
    plan.add(
        "reference_aug",
        Run("reference_aug", "stage1_action", steps, overrides=dict(AUGMENTATION)),
        about="reference trained with random homography views and photometric jitter of the global image "
        "(the augmentation control: rectify's synthetic views without a fusion module)",
        kind="control",
    )
    plan.add(
        "mixing_aug",
        Run("mixing_aug", "stage1_action", steps, overrides={"policy.view_mixing": "true", **AUGMENTATION}),
        about="mixing with the same augmentation as reference_aug",
        kind="control",
    )
    # The wrist camera alone (no global view at all): what the global view adds over it.
    wrist_only = {
        "policy.reference_image_key": "observation.images.wrist",
        "policy.wrist_image_keys": "[]",
        "policy.auxiliary_image_keys": "[]",
    }
    plan.add(
        "wrist_only",
        Run("wrist_only", "stage1_action", steps, overrides=wrist_only),
        about="the wrist camera alone (no global view): how much the global view is needed at all",
    )


def _paper_ablations(plan: _Plan, chosen: set[str], prefix: str, base: str, fusion: str) -> None:
    """The paper's alignment-loss, curriculum and frozen-policy ablations of the ``base`` chain."""
    if f"{prefix}mse" in chosen:
        mse = {"policy.alignment_loss": "mse"}
        plan.chain(
            f"{base}_mse", fusion, mse, mse, about=f"{base} with the mse alignment loss", kind="ablation"
        )
    if f"{prefix}onepass" in chosen:
        one_pass = {"policy.curriculum": "one_pass"}
        about = f"{base} with the one-pass view curriculum"
        plan.chain(f"{base}_onepass", fusion, one_pass, one_pass, about=about, kind="ablation")
    if f"{prefix}frozen" in chosen:
        frozen = Run(
            f"{base}_frozen_s3",
            "stage3_joint",
            plan.steps.s3,
            init=f"{base}_s2",
            overrides={"policy.freeze_policy": "true"},
        )
        plan.add(f"{base}_frozen", frozen, about=f"{base}'s stage 3 with the policy frozen", kind="ablation")


def _mlp_only_ablations(plan: _Plan, chosen: set[str], stage1_lr: float) -> None:
    """``nowrist`` (reference and lpaf_mlp without the wrist camera) and ``s3lr`` (lpaf_mlp's stage 3 at
    stage 1's learning rate instead of the stage-3 config's, 10x lower)."""
    if "nowrist" in chosen:
        nowrist = {"policy.wrist_image_keys": "[]"}
        plan.add(
            "reference_nowrist",
            Run("reference_nowrist", "stage1_action", plan.budget.steps, overrides=nowrist),
            about="reference without the wrist camera",
            kind="ablation",
        )
        about = "lpaf_mlp without the wrist camera (on reference_nowrist)"
        plan.chain("lpaf_mlp_nowrist", "mlp", nowrist, nowrist, "reference_nowrist", about, "ablation")
    if "s3lr" in chosen:
        s3lr = Run(
            "lpaf_mlp_s3lr_s3",
            "stage3_joint",
            plan.steps.s3,
            init="lpaf_mlp_s2",
            overrides={"policy.optimizer_lr": f"{stage1_lr:g}"},
        )
        plan.add(
            "lpaf_mlp_s3lr", s3lr, about="lpaf_mlp's stage 3 at stage 1's learning rate", kind="ablation"
        )


def _controls(plan: _Plan) -> None:
    """Controls of the fusion chains, from the same stage-1 checkpoint and for the same remaining steps:
    fine-tuning on the auxiliary views without any fusion (stage 3 with fusion none; its stage 2 would train
    nothing), and multi-view mixing continued from the reference checkpoint."""
    s = plan.steps
    plan.add(
        "none_ft",
        Run(
            "none_ft_s3",
            "stage3_joint",
            s.s2 + s.s3,
            init="reference",
            init_step=s.s1,
            overrides={"policy.fusion_type": "none"},
        ),
        about="stage 3 with fusion_type=none: fine-tuning on reference/auxiliary pairs without a fusion module",
        kind="control",
    )
    plan.add(
        "mixing_cont",
        Run(
            "mixing_cont",
            "stage1_action",
            s.s2 + s.s3,
            init="reference",
            init_step=s.s1,
            overrides={"policy.view_mixing": "true"},
        ),
        about="multi-view data mixing continued from the reference run's stage-1 checkpoint",
        kind="control",
    )


def _warp_policies(plan: _Plan, chosen: set[str]) -> None:
    """Ours, planned last: attention, warp and rectify fusion, each of the last two also on the mixing run, and
    the warp ablations."""
    # Input-dependent token routing (what a per-token or fixed-mixing map lacks).
    plan.chain(
        "lpaf_attn", "attention", about="ours: attention fusion (input-dependent token routing), stages 1-3"
    )
    # An input-dependent resampling of the token grid by the predicted turn of the camera.
    about = (
        "ours: predicts the camera's turn and resamples the token grid with a learned homography of it (then the "
        "paper's per-token MLP), stages 1-3"
    )
    plan.chain("lpaf_warp", "warp", about=about)
    # Stacked with multi-view data: the warp chain on the mixing run's stage-1 checkpoint.
    about = "lpaf_warp's stages 2-3 on the mixing run's stage-1 checkpoint (fusion stacked with mixing)"
    plan.chain("lpaf_warp_mix", "warp", {"policy.view_mixing": "false"}, stage1="mixing", about=about)
    # The global image rectified onto the reference view by a predicted homography (any camera move).
    about = (
        "ours, the headline method: rectifies the global image onto the reference view with a predicted "
        "homography (any camera move), then the paper's per-token MLP; stages 1-3"
    )
    plan.chain("lpaf_rect", "rectify", about=about)
    # One-camera mode: stages 2 and 3 learn from synthetic views of the reference stream alone.
    one_cam = {"policy.single_camera": "true"}
    about = (
        "lpaf_rect in one-camera mode: stages 2-3 learn from synthetic views of the reference camera alone"
    )
    plan.chain(
        "lpaf_rect_1cam",
        "rectify",
        one_cam,
        one_cam,
        about=about,
        warmup_per_s2=ONE_CAMERA_REGRESSOR_STEPS_PER_S2,
    )
    about = "lpaf_rect's stages 2-3 on the mixing run's stage-1 checkpoint (rectify stacked with mixing)"
    plan.chain("lpaf_rect_mix", "rectify", {"policy.view_mixing": "false"}, stage1="mixing", about=about)
    _paper_ablations(plan, chosen, "warp_", "lpaf_warp", "warp")
    if "warp_noaug" in chosen:  # the turn predictor learns from the recorded streams only
        noaug = {"policy.fusion_pose_augment_deg": "0"}
        about = "lpaf_warp without the synthetic turned views"
        plan.chain("lpaf_warp_noaug", "warp", noaug, noaug, about=about, kind="ablation")


@dataclass(frozen=True)
class Oracle:
    """An oracle label: the checkpoint of ``policy``, evaluated on the sweep and the camera-move parts with the
    exact homography of each viewpoint's or episode's camera pose instead of its prediction (lpaf-sweep
    --oracle-labels); ``about`` for --help."""

    policy: str
    about: str


ORACLES = {
    "lpaf_rect_oracle": Oracle(
        "lpaf_rect",
        "lpaf_rect's checkpoint rectifying with the exact homography of each viewpoint's or episode's camera pose "
        "instead of its prediction: the upper bound of rectify, given the calibration",
    ),
}


def _lpaf_plan(b: Budget, ablations: bool | set[str] | frozenset[str], stage1_lr: float) -> _Plan:
    """The plan of :func:`plan_runs`, with what each policy is (``_Plan.about``, ``_Plan.kind``)."""
    chosen = chosen_ablations(ablations)
    plan = _Plan(b, stage_steps(b))
    _stage1_policies(plan)
    about = "FTM-style per-channel affine fusion, stages 2+3 on the reference run's stage-1 checkpoint"
    plan.chain("affine", "affine", about=about)
    plan.chain("lpaf_mlp", "mlp", about="the paper's per-token MLP fusion, stages 1-3")
    plan.chain("lpaf_mixer", "mixer", about="ours: token+channel-mixing MLP fusion, stages 1-3")
    _paper_ablations(plan, chosen, "", "lpaf_mlp", "mlp")
    _mlp_only_ablations(plan, chosen, stage1_lr)
    _controls(plan)
    _warp_policies(plan, chosen)
    for label, oracle in ORACLES.items():
        plan.evaluate[label] = plan.evaluate[oracle.policy]
        plan.about[label] = oracle.about
        plan.kind[label] = "oracle"
    return plan


def plan_runs(
    b: Budget, ablations: bool | set[str] | frozenset[str], stage1_lr: float = 1e-3
) -> tuple[list[Run], dict[str, str]]:
    """The training runs in dependency order, and {policy label: final run name} for evaluation.

    ``ablations``: True for all of ``ABLATIONS``, or the subset to plan. ``stage1_lr``: the task's stage-1
    learning rate, which the ``s3lr`` ablation uses for stage 3."""
    plan = _lpaf_plan(b, ablations, stage1_lr)
    return plan.runs, plan.evaluate


@dataclass(frozen=True)
class PolicyInfo:
    """What ``lpaf-reproduce --help`` says of a planned policy: what it is, and its kind (``POLICY_KINDS``)."""

    about: str
    kind: str


def _described(plan: _Plan) -> dict[str, PolicyInfo]:
    return {label: PolicyInfo(plan.about[label], plan.kind[label]) for label in plan.evaluate}


def describe_policies(ablations: bool | set[str] | frozenset[str] = False) -> dict[str, PolicyInfo]:
    """Every policy :func:`plan_runs` plans with ``ablations`` (the --policies it accepts), in plan order,
    with what it is: the source of ``lpaf-reproduce --help``'s lists of policies."""
    return _described(_lpaf_plan(BUDGETS["smoke"], ablations, 1e-3))


def describe_adapter_policies(base: str) -> dict[str, PolicyInfo]:
    """Every policy :func:`plan_adapter_runs` plans for ``base`` (the --policies of --base), with what it is."""
    return _described(_adapter_plan(BUDGETS["smoke"], base, 1e-3))


# Policies of LeRobot's own types that lpaf-reproduce --base compares with and without lpaf_adapter; each has a
# stage-1 config configs/<task>/<base>_reference.json (trained on the reference and wrist cameras only):
# name -> what it is, for --help.
ADAPTER_BASES = {
    "act": "LeRobot's ACT (no instruction input: buttons3d needs --target-color)",
}
# Those among them that read no instruction (buttons3d then needs a button named in every episode).
NO_INSTRUCTION_BASES = ("act",)


def plan_adapter_runs(b: Budget, base: str, base_lr: float) -> tuple[list[Run], dict[str, str]]:
    """The comparison of a LeRobot policy type ``base`` (e.g. ACT) with and without ``lpaf_adapter``.

    ``<base>_reference`` trains on the reference view for the whole budget; ``<base>_lpaf_rect`` wraps its
    checkpoint at the end of stage 1 in ``lpaf_adapter`` (rectify fusion) for stages 2 and 3, and
    ``<base>_lpaf_rect_1cam`` does so in the one-camera mode (synthetic views of the reference camera, no
    auxiliary camera); ``<base>_mixing_cont`` goes on from the same checkpoint for the same remaining steps with
    multi-view data mixing (the adapter's joint stage with fusion ``none``: a random global stream per sample, at
    the base's stage-1 learning rate ``base_lr``), and ``<base>_reference_aug`` on the reference view alone with
    :data:`AUGMENTATION` (the same joint stage, reference pairs only). Every policy gets the budget's total
    steps.

    Returns:
        The training runs in dependency order, and {policy label: final run name}.
    """
    plan = _adapter_plan(b, base, base_lr)
    return plan.runs, plan.evaluate


def _adapter_plan(b: Budget, base: str, base_lr: float) -> _Plan:
    """The plan of :func:`plan_adapter_runs`, with what each policy is."""
    if base not in ADAPTER_BASES:
        raise ValueError(f"unknown base policy type {base!r}, expected one of {list(ADAPTER_BASES)}")
    plan = _Plan(b, stage_steps(b))
    s = plan.steps
    ref = f"{base}_reference"
    wrap = {"init": ref, "init_step": s.s1, "init_flag": "policy.base_policy_path"}
    plan.add(
        ref, Run(ref, ref, b.steps), about=f"{base} on the reference and wrist cameras, the whole budget"
    )
    mixing = {
        "policy.training_stage": "joint",
        "policy.fusion_type": "none",
        "policy.curriculum": "one_pass",
        "policy.optimizer_lr": f"{base_lr:g}",
    }
    plan.add(
        f"{base}_mixing_cont",
        Run(f"{base}_mixing_cont", "adapter_stage2_fusion", s.s2 + s.s3, overrides=mixing, **wrap),
        about=f"multi-view data mixing continued from {ref}'s stage-1 checkpoint (lpaf_adapter, fusion none)",
        kind="control",
    )
    s2 = Run(
        f"{base}_lpaf_rect_s2",
        "adapter_stage2_fusion",
        s.s2,
        overrides={
            "policy.fusion_type": "rectify",
            "policy.curriculum_steps_per_view": str(max(1, s.s2 // 2)),
        },
        **wrap,
    )
    s3 = Run(f"{base}_lpaf_rect_s3", "adapter_stage3_joint", s.s3, init=s2.name)
    about = f"{ref}'s stage-1 checkpoint wrapped in lpaf_adapter with the rectify fusion, stages 2-3"
    plan.add(f"{base}_lpaf_rect", s2, s3, about=about)
    # The augmentation control: the same remaining steps on the reference view alone (reference pairs only, no
    # fusion) with lpaf's augmentation of the global image (random homography views of rectify's family and
    # photometric jitter; the wrist camera untouched), at the base's own learning rate.
    augmented = {**mixing, "policy.reference_pair_prob": "1.0", **AUGMENTATION}
    plan.add(
        f"{base}_reference_aug",
        Run(f"{base}_reference_aug", "adapter_stage2_fusion", s.s2 + s.s3, overrides=augmented, **wrap),
        about=f"{ref}'s stage-1 checkpoint continued on the reference view for the remaining steps with random "
        "homography views and photometric jitter of the global image (lpaf_adapter, fusion none: the "
        "augmentation control of rectify's synthetic views)",
        kind="control",
    )
    # One-camera mode: stages 2 and 3 learn from synthetic views of the reference stream alone.
    one_cam = {"policy.single_camera": "true"}
    s2 = Run(
        f"{base}_lpaf_rect_1cam_s2",
        "adapter_stage2_fusion",
        s.s2,
        overrides={"policy.fusion_type": "rectify", **one_cam},
        **wrap,
    )
    s3 = Run(f"{base}_lpaf_rect_1cam_s3", "adapter_stage3_joint", s.s3, init=s2.name, overrides=dict(one_cam))
    about = f"{base}_lpaf_rect in one-camera mode: stages 2-3 learn from synthetic views of the reference camera alone"
    plan.add(f"{base}_lpaf_rect_1cam", s2, s3, about=about)
    return plan


def select_policies(
    runs: list[Run], evaluate: dict[str, str], policies: set[str] | None
) -> tuple[list[Run], dict[str, str]]:
    """Keep only the policies named in ``policies`` (None: all) and the runs they start from."""
    if policies is None:
        return runs, evaluate
    unknown = policies - set(evaluate)
    if unknown:
        raise ValueError(f"unknown policies {sorted(unknown)}, expected a subset of {list(evaluate)}")
    needed = {name for label in policies for name in run_chain(runs, evaluate[label])}
    return [r for r in runs if r.name in needed], {k: v for k, v in evaluate.items() if k in policies}


def run_chain(runs: list[Run], name: str | None) -> list[str]:
    """The names of the runs that ``name`` starts from, first to last, then ``name`` (none for None)."""
    by_name = {r.name: r for r in runs}

    def chain(name: str | None) -> list[str]:
        return [] if name is None else [*chain(by_name[name].init), name]

    return chain(name)


# ----------------------------------------------------------------------------------------------------------
# What is evaluated
# ----------------------------------------------------------------------------------------------------------


def sweep_azimuths(b: Budget) -> list[int]:
    return list(range(-90, 91, b.sweep_step_deg))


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
    # Appearance changes alone (the camera at the reference pose) and with random remounts: APPEARANCE_SET.
    "appearance": {},
}
MOVE_SETS["appearance_remount"] = dict(MOVE_SETS["remount"])


def move_set(task: str, kind: str) -> dict[str, str]:
    """The ranges of camera-move part ``kind`` for ``task``: :data:`MOVE_SETS`' but for the small moves, which
    nudge the task's own reference camera (azimuth +-10 deg, its elevation +-5 deg, its distance +-5%: the
    table tasks' 50,60 and 0.855,0.945; metaworld_mv's reference camera is lower)."""
    if kind != "small_moves":
        return MOVE_SETS[kind]
    from lerobot_lpaf.tools.record.settings import env_config_class

    cfg = env_config_class(task)
    el, dist = float(cfg.camera_elevation), float(cfg.camera_distance)
    return {
        "azimuth": MOVE_SETS[kind]["azimuth"],
        "elevation": f"{el - 5:g},{el + 5:g}",
        "distance": f"{round(dist * 0.95, 6):g},{round(dist * 1.05, 6):g}",
    }


# The scene's look, drawn per episode (lpaf-sweep --appearance, envs.appearance): the light's intensity, colour
# and direction, the headlight, the table, floor and wall colours and up to 3 distractor objects on the table.
# General ranges, not tuned to any policy; no training run sees these scenes (the fusion's regressor learns
# from synthetic photometric jitter of the training images only).
APPEARANCE_SET = ",".join(
    (
        "headlight_intensity=0.5..1.5",
        "light_intensity=0.3..2.0",
        "light_rgb=0.75/0.75/0.75..1/1/1",
        "light_azimuth_deg=-180..180",
        "light_elevation_deg=30..90",
        "table_rgb=0.7/0.7/0.65..1/1/1",
        "floor_rgb=0.1/0.1/0.1..0.7/0.7/0.7",
        "wall_rgb=0.2/0.15/0.1..0.7/0.6/0.5",
        "n_distractors=0..3",
    )
)
# The camera-move parts whose episodes also draw the appearance.
APPEARANCE_MOVES = ("appearance", "appearance_remount")
# What the tables call each camera-move part: (column heading, table title).
MOVE_TITLES = {
    "remount": ("random remounts", "random remounts (each episode at a random camera pose)"),
    "small_moves": ("small moves", "small moves (each episode at a slightly moved reference camera)"),
    "appearance": (
        "appearance",
        "appearance changes alone (light, colours and distractors drawn per episode; the reference camera pose)",
    ),
    "appearance_remount": (
        "appearance + remounts",
        "appearance changes with random remounts (each episode a random look and a random camera pose)",
    ),
}

# Episode seeds of the evaluation parts. Episode i of a part runs with seed (its first episode seed) + i,
# the first ones counted from --eval-seed E: sweep E, remount E + 100000, small_moves E + 200000, appearance
# E + 300000, appearance_remount E + 400000 (fresh layouts for each part). Without
# --eval-seed, E is the training seed + DEFAULT_EVAL_SEED_OFFSET, so that every training seed gets its own
# layouts (and the folders made before --eval-seed existed keep their recorded seeds).
DEFAULT_EVAL_SEED_OFFSET = 200_000
EVAL_SEED_OFFSET = {
    "sweep": 0,
    "remount": 100_000,
    "small_moves": 200_000,
    "appearance": 300_000,
    "appearance_remount": 400_000,
}
# The camera-move parts' first episode seeds as offsets from the training seed (the default --eval-seed).
MOVE_SEED_OFFSET = {kind: DEFAULT_EVAL_SEED_OFFSET + EVAL_SEED_OFFSET[kind] for kind in MOVE_SETS}


def eval_seed_of(seed: int, eval_seed: int | None = None) -> int:
    """The first episode seed E of the evaluation parts: ``eval_seed``, or by default ``seed`` + 200000."""
    return seed + DEFAULT_EVAL_SEED_OFFSET if eval_seed is None else eval_seed


def first_episode_seed(part: str, seed: int, eval_seed: int | None = None) -> int:
    """The episode seed of the first episode of evaluation part ``part`` (sweep, remount, small_moves).

    Args:
        part: a key of :data:`EVAL_SEED_OFFSET`.
        seed: the training seed (``--seed``).
        eval_seed: ``--eval-seed`` (None: the default, ``seed`` + 200000).
    """
    return eval_seed_of(seed, eval_seed) + EVAL_SEED_OFFSET[part]
