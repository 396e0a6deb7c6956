"""Replay buffer of agent transitions for a discriminator (AMP's "replay" of past policies).

Until it is full every offered sample is stored; after that each offered sample replaces a
random stored one with probability ``keep_probability``, so the buffer holds a slowly
refreshed mixture of older policies' behaviour.
"""

from __future__ import annotations

import torch


class ReplayBuffer:
    def __init__(self, capacity: int, size: int, keep_probability: float, device: str = "cpu") -> None:
        self.capacity = capacity
        self.keep_probability = keep_probability
        self.data = torch.zeros((capacity, size), dtype=torch.float32, device=device)
        self.count = 0

    def __len__(self) -> int:
        return self.count

    def insert(self, samples: torch.Tensor, generator: torch.Generator) -> None:
        samples = samples.reshape(-1, self.data.shape[1]).to(self.data)
        free = self.capacity - self.count
        take = min(free, len(samples))
        if take:
            self.data[self.count : self.count + take] = samples[:take]
            self.count += take
        rest = samples[take:]
        if len(rest):
            keep = torch.rand(len(rest), generator=generator) < self.keep_probability
            kept = rest[keep.to(rest.device)]
            if len(kept):
                slots = torch.randint(0, self.capacity, (len(kept),), generator=generator)
                self.data[slots.to(self.data.device)] = kept

    def sample(self, n: int, generator: torch.Generator) -> torch.Tensor:
        if self.count == 0:
            raise ValueError("cannot sample an empty replay buffer")
        idx = torch.randint(0, self.count, (n,), generator=generator)
        return self.data[idx.to(self.data.device)]

    def state_dict(self) -> dict:
        return {"data": self.data[: self.count].clone(), "count": self.count,
                "capacity": self.capacity, "keep_probability": self.keep_probability}

    def load_state_dict(self, state: dict) -> None:
        if state["data"].shape[1] != self.data.shape[1]:
            raise ValueError("replay buffer width does not match")
        self.count = min(int(state["count"]), self.capacity)
        self.data.zero_()
        self.data[: self.count] = state["data"][: self.count].to(self.data)
