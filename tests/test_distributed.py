"""Training on several processes (DDP), at tiny scale on the CPU with the gloo backend.

- ``slow``: the real ``torchrun --standalone --nproc-per-node=2 $(which lerobot-train)`` on the tiny dataset
  of conftest, for lpaf's stages 1 -> 2 -> 3 (rectify fusion), each started from the previous checkpoint as
  configs/buttons3d chains them, and the adapter's stage 2 on a tiny ACT base (its stage 3 is not run here: a
  launch costs about a minute on 2 busy cores). Every checkpoint loads with ``from_pretrained`` and predicts a
  finite action chunk; rectify's template counts the reference images of both processes.
- the template's all-reduce and the per-rank view draws, in two gloo processes under DDP (no lerobot-train),
  and the single-process template.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import REPO_ID, TINY, dataset_batch
from safetensors.torch import load_file

from lerobot_lpaf.multiview.transform import view_generator
from lerobot_lpaf.policy.distributed import process_rank_and_count
from lerobot_lpaf.policy.fusion import RectifyFusion

BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs" / "buttons3d"
NPROC, BATCH = 2, 2
CHUNK = TINY["chunk_size"]  # also the tiny ACT base's (test_adapter.TINY_ACT)
AUX = [f"observation.images.global_{s}" for s in ("p45", "m45", "p90", "m90")]
TINY_FLAGS = [f"--policy.{k}={v}" for k, v in TINY.items() if k not in ("device", "push_to_hub")]
# --policy.device=cpu makes LeRobot build accelerate's Accelerator(cpu=True): MULTI_CPU over gloo.
RUN_FLAGS = [
    f"--dataset.repo_id={REPO_ID}",
    f"--batch_size={BATCH}",
    "--num_workers=0",
    "--log_freq=1",
    "--policy.device=cpu",
    "--trackio.enable=false",
]


def _torchrun(*args: str, timeout: int = 300) -> str:
    """``torchrun --standalone --nproc-per-node=2 lerobot-train ARGS`` (CPU, offline); its log."""
    cmd = [
        str(BIN / "torchrun"),
        "--standalone",
        f"--nproc-per-node={NPROC}",
        str(BIN / "lerobot-train"),
        *RUN_FLAGS,
        *args,
    ]
    env = dict(os.environ, HF_HUB_OFFLINE="1", OMP_NUM_THREADS="1")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"{' '.join(cmd)} failed ({proc.returncode}):\n{out[-4000:]}"
    assert f"{BATCH} x {NPROC} dp workers" in out  # LeRobot's banner: it really ran data-parallel
    return out


def _weights(ckpt: Path) -> dict[str, torch.Tensor]:
    return load_file(str(ckpt / "model.safetensors"))


def _predicts(policy_cls, ckpt: Path, root: Path) -> None:
    """The checkpoint loads with ``from_pretrained`` and predicts a finite chunk on inference inputs (the
    reference, wrist and state of dataset frames, through the checkpoint's own preprocessor)."""
    from lerobot.policies.factory import make_pre_post_processors

    policy = policy_cls.from_pretrained(ckpt)
    pre, _ = make_pre_post_processors(policy.config, pretrained_path=str(ckpt))
    raw = dataset_batch(root, chunk_size=1, batch_size=2)
    batch = pre({k: v for k, v in raw.items() if k not in AUX})
    chunk = policy.predict_action_chunk(batch)
    assert chunk.shape == (2, CHUNK, 2) and torch.isfinite(chunk).all()


@pytest.mark.slow
def test_lpaf_stages_under_ddp(mv_root, tmp_path):
    """lpaf stages 1 -> 2 -> 3 (rectify) with two processes: each checkpoint loads and predicts, the template
    counts both processes' reference images and continues from stage 2 into stage 3."""
    from lerobot_lpaf.policy import LpafPolicy

    data = f"--dataset.root={mv_root}"
    s1 = tmp_path / "s1"
    _torchrun(
        f"--config_path={CONFIGS / 'stage1_action.json'}",
        data,
        *TINY_FLAGS,
        "--steps=2",
        "--save_freq=2",
        f"--output_dir={s1}",
    )
    s1_ckpt = s1 / "checkpoints" / "last" / "pretrained_model"
    assert _weights(s1_ckpt)["curriculum_position"].tolist() == [0, 2]
    _predicts(LpafPolicy, s1_ckpt, mv_root)

    s2 = tmp_path / "s2"
    log = _torchrun(
        f"--config_path={CONFIGS / 'stage2_fusion.json'}",
        f"--policy.path={s1_ckpt}",
        data,
        "--policy.curriculum_steps_per_view=1",
        "--steps=3",
        "--save_freq=3",
        f"--output_dir={s2}",
    )
    assert "alignment_loss:" in log and "pose_loss:" in log
    s2_ckpt = s2 / "checkpoints" / "last" / "pretrained_model"
    w2 = _weights(s2_ckpt)
    assert w2["curriculum_position"].tolist() == [1, 3]
    # Every step adds both processes' reference images (rank 0's alone would be 3 x 2).
    assert float(w2["fusion.template_count"]) == 3 * BATCH * NPROC
    assert w2["fusion.template"].abs().sum() > 0
    _predicts(LpafPolicy, s2_ckpt, mv_root)

    s3 = tmp_path / "s3"
    log = _torchrun(
        f"--config_path={CONFIGS / 'stage3_joint.json'}",
        f"--policy.path={s2_ckpt}",
        data,
        "--steps=2",
        "--save_freq=2",
        f"--output_dir={s3}",
    )
    assert "action_loss:" in log and "alignment_loss:" in log
    s3_ckpt = s3 / "checkpoints" / "last" / "pretrained_model"
    w3 = _weights(s3_ckpt)
    assert w3["curriculum_position"].tolist() == [2, 2]
    assert float(w3["fusion.template_count"]) == (3 + 2) * BATCH * NPROC
    _predicts(LpafPolicy, s3_ckpt, mv_root)


@pytest.mark.slow
def test_adapter_stage2_under_ddp(mv_root, mv_meta, tmp_path):
    """The adapter's stage 2 (rectify) on a tiny ACT base with two processes. (Its stage 3 is left out for the
    time a launch costs on 2 cores; it runs the same template update, and ACT's own training under DDP.)"""
    from test_adapter import act_config, train_tiny_base

    from lerobot_lpaf.adapter import LpafAdapterPolicy

    base = train_tiny_base(act_config(mv_meta), mv_meta, mv_root, tmp_path / "base", steps=0)
    s2 = tmp_path / "s2"
    log = _torchrun(
        f"--config_path={CONFIGS / 'adapter_stage2_fusion.json'}",
        f"--policy.base_policy_path={base}",
        f"--dataset.root={mv_root}",
        "--policy.curriculum_steps_per_view=1",
        "--steps=2",
        "--save_freq=2",
        f"--output_dir={s2}",
    )
    assert "alignment_loss:" in log and "pose_loss:" in log
    s2_ckpt = s2 / "checkpoints" / "last" / "pretrained_model"
    w2 = _weights(s2_ckpt)
    assert w2["curriculum_position"].tolist() == [1, 2]
    assert float(w2["fusion.template_count"]) == 2 * BATCH * NPROC  # ACT encodes one observation step
    _predicts(LpafAdapterPolicy, s2_ckpt, mv_root)


# ---------------------------------------------------------------------------------------------------------
# The collective parts, in two forked gloo processes (no lerobot-train)
# ---------------------------------------------------------------------------------------------------------
def _images(rank: int, step: int) -> torch.Tensor:
    """The (3, 3, 32, 32) reference images rank ``rank`` sees at ``step``."""
    return torch.rand(3, 3, 32, 32, generator=torch.Generator().manual_seed(100 * rank + step))


class _Step(torch.nn.Module):
    """A training forward that updates the template, as lpaf's does, wrapped in DDP below."""

    def __init__(self):
        super().__init__()
        self.fusion = RectifyFusion(8, 8, 32, 8, 8, align_starts=1, synthetic_turn=0.0)

    def forward(self, images: torch.Tensor, tokens: torch.Tensor) -> torch.Tensor:
        self.fusion.update_template(images)
        return self.fusion(tokens).square().mean()


def _worker(rank: int, init: str, out: Path) -> None:
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=NPROC)
    try:
        torch.manual_seed(0)
        # LeRobot's DDP settings: find_unused_parameters=True (the regressor is unused here), broadcast_buffers=True
        model = torch.nn.parallel.DistributedDataParallel(_Step(), find_unused_parameters=True)
        opt = torch.optim.SGD(model.parameters(), lr=0.1)
        for step in range(2):
            model(_images(rank, step), torch.randn(2, 4, 8)).backward()
            opt.step()
            opt.zero_grad()
        fusion = model.module.fusion
        draws = torch.rand(8, generator=view_generator(3, "fusion", 7, process_rank_and_count()[0]))
        torch.save(
            {"template": fusion.template, "count": fusion.template_count, "draws": draws},
            out / f"rank{rank}.pt",
        )
    finally:
        dist.destroy_process_group()


# Forked, not spawned: a spawned process imports lerobot again (about a minute on 2 busy cores). The parent's only
# other thread is an idle native one (a library's), which Python warns about; a hang fails the join's timeout.
@pytest.mark.filterwarnings("ignore:This process .* is multi-threaded:DeprecationWarning")
def test_template_is_the_mean_over_all_processes_and_views_are_drawn_per_rank(tmp_path):
    import torch.nn.functional as F  # noqa: N812

    ctx = multiprocessing.get_context("fork")
    init = f"file://{tmp_path / 'rendezvous'}"
    procs = [ctx.Process(target=_worker, args=(rank, init, tmp_path)) for rank in range(NPROC)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
    assert all(p.exitcode == 0 for p in procs), [p.exitcode for p in procs]
    ranks = [torch.load(tmp_path / f"rank{r}.pt") for r in range(NPROC)]

    seen = torch.cat([_images(r, s) for r in range(NPROC) for s in range(2)])  # (12, 3, 32, 32)
    expected = F.interpolate(seen, size=(32, 32), mode="area").mean(0, keepdim=True)
    for state in ranks:
        assert float(state["count"]) == len(seen)
        torch.testing.assert_close(state["template"], expected)
    # rank 0 draws as a single process did before ranks were part of the seed; rank 1 its own views
    before = torch.Generator().manual_seed(3 * 1_000_003 + 1 * 10_007 + 7)
    torch.testing.assert_close(ranks[0]["draws"], torch.rand(8, generator=before))
    torch.testing.assert_close(ranks[0]["draws"], torch.rand(8, generator=view_generator(3, "fusion", 7)))
    assert not torch.equal(ranks[0]["draws"], ranks[1]["draws"])


def test_single_process_template_is_unchanged():
    """Without a process group the template is the plain running mean (no collective)."""
    fusion = RectifyFusion(8, 8, 32, 8, 8, align_starts=1, synthetic_turn=0.0)
    fusion.update_template(_images(0, 0))
    fusion.update_template(_images(0, 1))
    torch.testing.assert_close(
        fusion.template, torch.cat([_images(0, 0), _images(0, 1)]).mean(0, keepdim=True)
    )
    assert float(fusion.template_count) == 6
