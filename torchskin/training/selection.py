"""Epoch selection for joint training: keep the state whose validation score is lowest, the start included."""
from __future__ import annotations

import copy

import torch
from torch import nn

SELECTION_KEY = "joint_selection"


class EpochSelection:
    """The best (lowest-scoring) epoch offered so far and a copy of the module's state then.

    Epoch 0 is the start (before any step); a later epoch replaces the best only when its score
    is strictly lower, so ties keep the earlier (the start's) state.
    """

    def __init__(self):
        self.epoch: int | None = None
        self.score = float("inf")
        self.state: dict[str, torch.Tensor] | None = None

    def offer(self, epoch: int, score: float, module: nn.Module) -> bool:
        """Keep ``module``'s state if ``score`` beats the best so far; True when it did."""
        if self.epoch is not None and not score < self.score:
            return False
        self.epoch, self.score = int(epoch), float(score)
        self.state = {k: v.detach().clone() for k, v in module.state_dict().items()}
        return True

    def restore(self, module: nn.Module) -> None:
        """Load the best state into ``module`` (nothing when none was offered)."""
        if self.state is not None:
            module.load_state_dict(copy.copy(self.state))

    def state_dict(self) -> dict:
        return {"epoch": self.epoch, "score": self.score, "state": self.state}

    def load_state_dict(self, record: dict) -> None:
        self.epoch, self.score, self.state = record["epoch"], float(record["score"]), record["state"]
