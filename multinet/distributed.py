"""Distributed training plumbing: torchrun's environment -> a process group, and back.

`torchrun --nproc-per-node N -m ...` (or several nodes) sets RANK, WORLD_SIZE, LOCAL_RANK,
LOCAL_WORLD_SIZE, MASTER_ADDR and MASTER_PORT; without them the trainer runs as one process.
CUDA processes use nccl and one GPU each (cuda:LOCAL_RANK); CPU processes use gloo.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as tdist


@dataclass(frozen=True)
class DistEnv:
    """This process's place in the job: rank of world, local world size, its device."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0
    local_world: int = 1
    device: torch.device = torch.device("cpu")
    owns_group: bool = False  # we created the process group, so we destroy it


def setup_distributed() -> DistEnv:
    """Join the process group torchrun describes (or an existing one); one process otherwise."""
    if tdist.is_available() and tdist.is_initialized():
        return _env(owns=False)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1 or not tdist.is_available():
        return DistEnv()
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if torch.cuda.is_available():
        torch.cuda.set_device(local_rank)
        tdist.init_process_group("nccl")
    else:
        tdist.init_process_group("gloo")
    return _env(owns=True)


def _env(owns: bool) -> DistEnv:
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    cuda = torch.cuda.is_available() and tdist.get_backend() == "nccl"
    device = torch.device("cuda", local_rank) if cuda else torch.device("cpu")
    return DistEnv(
        rank=tdist.get_rank(), world=tdist.get_world_size(), local_rank=local_rank,
        local_world=int(os.environ.get("LOCAL_WORLD_SIZE", tdist.get_world_size())),
        device=device, owns_group=owns,
    )


def teardown_distributed(env: DistEnv) -> None:
    if env.owns_group and tdist.is_initialized():
        tdist.destroy_process_group()


def all_reduce_sum(t: torch.Tensor, env: DistEnv) -> torch.Tensor:
    """Sum a CPU tensor over all processes (validation sums and counts); identity for one."""
    if env.world <= 1:
        return t
    if tdist.get_backend() == "nccl":
        out = t.to(env.device)
        tdist.all_reduce(out)
        return out.cpu()
    out = t.clone()
    tdist.all_reduce(out)
    return out


def average_buffers(module: torch.nn.Module, env: DistEnv) -> None:
    """Average float buffers (BatchNorm running statistics) over processes, in place.

    DDP keeps parameters identical but each process's BatchNorm statistics come from its own
    batches; averaging before validation and saving makes every replica the same network, with
    statistics estimated from all the data.
    """
    if env.world <= 1:
        return
    for buf in module.buffers():
        if buf.is_floating_point():
            tdist.all_reduce(buf)
            buf.div_(env.world)
