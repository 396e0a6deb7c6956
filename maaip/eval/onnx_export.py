"""The trained policy as ONNX, for game engines (Unity Sentis / Barracuda, Unreal NNE).

Graph ``fighter`` (opset 17)::

    inputs   obs      (N, 274) float32   the fighter's raw observation (maaip.sim.observations)
             fighter  (N,)     int64     0 or 1: which fighter of the bout it drives
             heading  (N, 2)   float32   heading-task runs only: target direction in the
                                         fighter's heading frame
    output   action   (N, 28)  float32   deterministic action in radians: an exponential map
                                         per ball joint and one angle per elbow/knee
                                         (layout: maaip.sim.actions)

Observation normalisation (the run's running mean/std, clipped) is inside the graph, so an
engine feeds raw features. The exporter is torch's TorchScript-based one: the dynamo-based
default needs onnxscript, which is not in our stack, and this graph is a plain MLP.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from maaip.data.takes import atomic_path
from maaip.errors import require_suffix
from maaip.rl.inference import TrainedPolicy, load_policy

OPSET = 17


class _ExportedPolicy(nn.Module):
    def __init__(self, trained: TrainedPolicy) -> None:
        super().__init__()
        self.policy = trained.policy.cpu().float()
        norm = trained.normalizer
        self.register_buffer("mean", norm.mean.detach().cpu().float().clone())
        self.register_buffer("std", norm.std.detach().cpu().float().clone())
        self.clip = float(norm.clip)
        self.heading = trained.heading

    def forward(self, obs: torch.Tensor, fighter: torch.Tensor, heading: torch.Tensor | None = None) -> torch.Tensor:
        x = ((obs - self.mean) / self.std).clamp(-self.clip, self.clip)
        if self.heading:
            x = torch.cat([x, heading], dim=-1)
        return self.policy.to_action(self.policy.mean(x, fighter))


@dataclass(frozen=True)
class OnnxExport:
    """What :func:`export_onnx` wrote: the file and its graph's inputs, for the user's engine."""

    path: Path
    inputs: tuple[tuple[str, tuple[int, ...]], ...]  # (name, shape without the batch axis)
    action_size: int

    def signature(self) -> str:
        """``inputs obs (N, 274), fighter (N,); output action (N, 28) radians``."""
        def shape(dims: tuple[int, ...]) -> str:
            return f"(N, {', '.join(map(str, dims))})" if dims else "(N,)"

        inputs = ", ".join(f"{name} {shape(dims)}" for name, dims in self.inputs)
        return f"inputs {inputs}; output action {shape((self.action_size,))} radians"


def export_onnx(run: Path | str, output: Path | str) -> OnnxExport:
    """Write the run's policy to ``output`` (atomically); say what the graph takes and gives."""
    output = require_suffix(output, ".onnx", "the policy is exported as ONNX")
    trained = load_policy(run, device="cpu")
    model = _ExportedPolicy(trained).eval()
    n_obs = trained.normalizer.size
    args: tuple[torch.Tensor, ...] = (torch.zeros(2, n_obs), torch.tensor([0, 1]))
    inputs: list[tuple[str, tuple[int, ...]]] = [("obs", (n_obs,)), ("fighter", ())]
    if trained.heading:
        args += (torch.zeros(2, 2),)
        inputs.append(("heading", (2,)))
    names = [name for name, _ in inputs]
    with atomic_path(output) as tmp:
        torch.onnx.export(
            model, args, str(tmp), dynamo=False, opset_version=OPSET, input_names=names, output_names=["action"],
            dynamic_axes={name: {0: "batch"} for name in [*names, "action"]},
        )
    with torch.no_grad():
        action_size = int(model(*args).shape[-1])
    return OnnxExport(output, tuple(inputs), action_size)


def torch_reference(run: Path | str, obs: np.ndarray, fighter: np.ndarray, heading: np.ndarray | None = None) -> np.ndarray:
    """The same actions computed by torch, for checking an exported file."""
    trained = load_policy(run, device="cpu")
    return trained.act(obs[:, None], fighter[:, None], heading=None if heading is None else heading[:, None])[:, 0]
