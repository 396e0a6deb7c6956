"""torch.distributed helpers: process-group setup from torchrun's environment, gradient and
statistics all-reduce. Everything is a no-op in a single process.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.distributed as dist
from torch import nn


@dataclass(frozen=True)
class DistInfo:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    #: Processes of this run on this machine.
    local_world_size: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def active() -> bool:
    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def setup(device: str) -> DistInfo:
    """Join the process group when launched by torchrun (WORLD_SIZE > 1): gloo on CPU, NCCL on GPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistInfo()
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.startswith("cuda") else "gloo")
    local = int(os.environ.get("LOCAL_RANK", "0"))
    if device.startswith("cuda"):
        torch.cuda.set_device(local)
    return DistInfo(rank=dist.get_rank(), world_size=dist.get_world_size(), local_rank=local,
                    local_world_size=int(os.environ.get("LOCAL_WORLD_SIZE", "1")))


def teardown() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def comm_device() -> torch.device:
    """Where collective tensors must live: the local GPU under NCCL, else the CPU."""
    if active() and dist.get_backend() == "nccl":
        return torch.device("cuda", torch.cuda.current_device())
    return torch.device("cpu")


def all_reduce_sum(x: torch.Tensor) -> torch.Tensor:
    if active():
        y = x.to(comm_device(), copy=True)
        dist.all_reduce(y, op=dist.ReduceOp.SUM)
        return y.to(x.device)
    return x


def all_reduce_mean(x: torch.Tensor) -> torch.Tensor:
    if active():
        return all_reduce_sum(x) / dist.get_world_size()
    return x


def any_rank(flag: bool) -> bool:
    """True on every rank if ``flag`` is true on any rank."""
    if not active():
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=comm_device())
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def all_ranks(flag: bool) -> bool:
    """True on every rank if ``flag`` is true on every rank."""
    return not any_rank(not flag)


def barrier() -> None:
    if active():
        dist.barrier()


def average_gradients(modules: list[nn.Module]) -> None:
    """Average the gradients of ``modules`` over ranks with one flat all-reduce."""
    if not active():
        return
    grads = [p.grad for m in modules for p in m.parameters() if p.grad is not None]
    if not grads:
        return
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat, op=dist.ReduceOp.SUM)
    flat /= dist.get_world_size()
    offset = 0
    for g in grads:
        g.copy_(flat[offset : offset + g.numel()].view_as(g))
        offset += g.numel()


def broadcast_parameters(modules: list[nn.Module]) -> None:
    """Make every rank start from rank 0's parameters and buffers."""
    if not active():
        return
    for m in modules:
        for t in list(m.parameters()) + list(m.buffers()):
            dist.broadcast(t.data, src=0)


def parameter_spread(modules: list[nn.Module]) -> float:
    """max over ranks minus min over ranks of a parameter checksum (0.0 when in sync)."""
    if not active():
        return 0.0
    with torch.no_grad():
        checksum = torch.stack([p.detach().double().sum() + (p.detach().double() ** 2).sum()
                                for m in modules for p in m.parameters()]).sum().reshape(1).to(comm_device())
    hi, lo = checksum.clone(), checksum.clone()
    dist.all_reduce(hi, op=dist.ReduceOp.MAX)
    dist.all_reduce(lo, op=dist.ReduceOp.MIN)
    return float((hi - lo).item())
