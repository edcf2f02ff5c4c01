"""The few things lpaf does across the processes of a data-parallel run (``torchrun ... lerobot-train``: DDP,
or FSDP through ``--parallelism.dp_shard``). Without a process group (a single process) they do nothing."""

from __future__ import annotations

import torch.distributed as dist
from torch import Tensor


def process_rank_and_count() -> tuple[int, int]:
    """(rank, number of processes) of the default process group; (0, 1) without one."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def sum_over_processes(tensor: Tensor) -> Tensor:
    """``tensor`` summed over every process of the default process group, in place (and returned); unchanged
    in a single process. A collective: every process must call it, in the same order as the others."""
    if process_rank_and_count()[1] > 1:
        dist.all_reduce(tensor, op=dist.ReduceOp.SUM)
    return tensor
