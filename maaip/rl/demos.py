"""Demonstrations for the discriminators and reference states for episode starts.

Motion prior D^M: (o_self_t, o_self_t+1) pairs of the single-actor dataset (both fighters).
Interaction prior D^I_i: (o_t, o_self_t+1) of fighter i. With one interaction dataset,
fighter i learns from actor i's perspective of every pair; with one dataset per fighter (the
paper's transfer experiment) fighter i learns from both perspectives of its own dataset,
since both of its actors show that style. Reference states for RSI are the paired states of
the interaction dataset(s).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from maaip.errors import MaaipError, require_file

SELF_SIZE = 223
FULL_SIZE = 274


class DemonstrationError(MaaipError):
    """A dataset cannot be used for training."""


@dataclass
class Demonstrations:
    single: torch.Tensor                 # (N, 446) [o_self_t, o_self_t+1]
    interaction: list[torch.Tensor]      # per fighter (N_i, 497) [o_t, o_self_t+1]
    ref_qpos: np.ndarray | None = None   # (K, 2, 35)
    ref_qvel: np.ndarray | None = None   # (K, 2, 34)
    sources: dict = field(default_factory=dict)


def from_arrays(single_obs: np.ndarray, single_next: np.ndarray,
                interaction_obs: list[np.ndarray], interaction_next: list[np.ndarray],
                ref_qpos: np.ndarray | None = None, ref_qvel: np.ndarray | None = None,
                sources: dict | None = None) -> Demonstrations:
    """Build demonstrations from arrays: o_self (N, 223) pairs and per-fighter o (N_i, 274) / o_self' (N_i, 223)."""
    single_obs, single_next = np.asarray(single_obs), np.asarray(single_next)
    if single_obs.ndim != 2 or single_obs.shape[1] != SELF_SIZE or single_next.shape != single_obs.shape:
        raise DemonstrationError(f"single-actor transitions must be (N, {SELF_SIZE}) pairs, got {single_obs.shape}")
    if len(interaction_obs) != 2 or len(interaction_next) != 2:
        raise DemonstrationError("need interaction transitions for exactly two fighters")
    inter = []
    for obs, nxt in zip(interaction_obs, interaction_next):
        obs, nxt = np.asarray(obs), np.asarray(nxt)
        if obs.ndim != 2 or obs.shape[1] != FULL_SIZE or nxt.shape != (len(obs), SELF_SIZE):
            raise DemonstrationError(f"interaction transitions must be (N, {FULL_SIZE}) and (N, {SELF_SIZE}), got {obs.shape}, {nxt.shape}")
        if len(obs) == 0:
            raise DemonstrationError("an interaction dataset has no transitions")
        inter.append(torch.from_numpy(np.concatenate([obs, nxt], axis=1).astype(np.float32)))
    if len(single_obs) == 0:
        raise DemonstrationError("the single-actor dataset has no transitions")
    single = torch.from_numpy(np.concatenate([single_obs, single_next], axis=1).astype(np.float32))
    return Demonstrations(single, inter, ref_qpos, ref_qvel, sources or {})


def _check_hash(path: Path, attrs: dict, expected: str) -> None:
    found = attrs.get("obs_spec_hash")
    if found != expected:
        raise DemonstrationError(
            f"{path}: observation-spec hash {found!r} does not match this code's {expected!r}; "
            "rebuild the dataset (maaip retarget)"
        )


def load_demonstrations(single_path: Path | str, interaction_paths: list[Path | str]) -> Demonstrations:
    """Read ds.h5 and one (shared) or two (per-fighter) interaction datasets."""
    from maaip.data.datasets import read_interaction, read_single, require_policy_rate
    from maaip.sim.observations import FULL_SPEC

    single_path = Path(single_path)
    paths = [Path(p) for p in interaction_paths]
    if len(paths) not in (1, 2):
        raise DemonstrationError("give one interaction dataset, or one per fighter")
    for p in [single_path, *paths]:  # all of them before reading any
        require_file(p, DemonstrationError)
    single = read_single(single_path)
    _check_hash(single_path, single.attrs, FULL_SPEC.hash)
    require_policy_rate(single_path, single.clips, DemonstrationError)
    inters = []
    for p in paths:
        ds = read_interaction(p)
        _check_hash(p, ds.attrs, FULL_SPEC.hash)
        require_policy_rate(p, [clip for pair in ds.pairs for clip in pair], DemonstrationError)
        inters.append(ds)
    if len(inters) == 1:
        ds = inters[0]
        obs = [ds.obs[0], ds.obs[1]]
        nxt = [ds.next_self_obs[0], ds.next_self_obs[1]]
    else:
        obs = [np.concatenate([ds.obs[0], ds.obs[1]]) for ds in inters]
        nxt = [np.concatenate([ds.next_self_obs[0], ds.next_self_obs[1]]) for ds in inters]
    ref_qpos = np.concatenate([ds.qpos for ds in inters])
    ref_qvel = np.concatenate([ds.qvel for ds in inters])
    # Absolute, so that --resume from another folder still finds them.
    sources = {"single": str(single_path.resolve()), "interaction": [str(p.resolve()) for p in paths]}
    return from_arrays(single.obs, single.next_obs, obs, nxt, ref_qpos, ref_qvel, sources)
