"""The learner's training batch: a typed, checked bundle of padded episode tensors.

The Q replay and the graph buffer (``learner.replay``) make one; every family's ``update``
and ``graph_update`` read it. B episodes, padded to the longest one's T steps; N agents,
A actions, M factors, O obs dim, S state dim.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class Batch:
    obs: Tensor
    """[B, T+1, N, O], the env's dtype (uint8 or float32)."""
    state: Tensor
    """[B, T+1, S], the env's dtype."""
    avail: Tensor
    """Bool [B, T+1, N, A]; every action on padding steps (a well-formed graph)."""
    alive: Tensor
    """Bool [B, T+1, N]."""
    actions: Tensor
    """Long [B, T, N]."""
    rewards: Tensor
    """float32 [B, T], normalised as the replay is configured."""
    terminated: Tensor
    """Bool [B, T]: True at the last step of an episode that terminated."""
    mask: Tensor
    """Bool [B, T]: True on the steps inside each episode."""
    adjacency: Tensor
    """Bool [B, T+1, N, M]: the graph sampled at each step (column j: factor j's agents)."""
    lengths: Tensor
    """Long [B]: each episode's T."""
    graph_logp: Tensor | None = None
    """float32 [B, T+1, M]: each sampled factor's log-probability (the graph buffer)."""

    def __post_init__(self) -> None:
        B, T1, N = self.obs.shape[:3] if self.obs.dim() == 4 else (None, None, None)
        if B is None:
            raise ValueError(f"Batch.obs must be [B, T+1, N, O], got {tuple(self.obs.shape)}")
        T = T1 - 1
        M = self.adjacency.shape[-1] if self.adjacency.dim() == 4 else -1
        A = self.avail.shape[-1] if self.avail.dim() == 4 else -1
        want = {
            "state": ((B, T1), None),
            "avail": ((B, T1, N, A), torch.bool),
            "alive": ((B, T1, N), torch.bool),
            "actions": ((B, T, N), torch.long),
            "rewards": ((B, T), torch.float32),
            "terminated": ((B, T), torch.bool),
            "mask": ((B, T), torch.bool),
            "adjacency": ((B, T1, N, M), torch.bool),
            "lengths": ((B,), torch.long),
            "graph_logp": ((B, T1, M), torch.float32),
        }
        for name, (shape, dtype) in want.items():
            x = getattr(self, name)
            if x is None and name == "graph_logp":
                continue
            got = tuple(x.shape)[: len(shape)] if name == "state" else tuple(x.shape)
            if got != shape or (name == "state" and x.dim() != 3):
                raise ValueError(
                    f"Batch.{name}: shape {tuple(x.shape)}, expected {shape}"
                    + (" + (S,)" if name == "state" else "")
                    + f" (B={B}, T={T}, N={N}, A={A}, M={M})"
                )
            if dtype is not None and x.dtype != dtype:
                raise ValueError(f"Batch.{name}: dtype {x.dtype}, expected {dtype}")

    @property
    def T(self) -> int:
        return self.actions.shape[1]

    def tensors(self) -> dict[str, Tensor]:
        """field -> tensor, the fields that are set."""
        return {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) is not None
        }

    def to(self, device: torch.device | str) -> Batch:
        """This batch on ``device`` (itself when it is there already)."""
        device = torch.device(device)
        if self.obs.device == device:
            return self
        return dataclasses.replace(
            self, **{k: v.to(device, non_blocking=True) for k, v in self.tensors().items()}
        )

    def replace(self, **changes) -> Batch:
        """A copy with some fields changed (checked again)."""
        return dataclasses.replace(self, **changes)
