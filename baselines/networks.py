"""The two Q-networks of the hierarchical agent, and the RND module."""

from __future__ import annotations

import torch
from torch import nn

NEG = -1e9  # Q of a masked-out choice


def mlp(inp: int, hidden: int, out: int) -> nn.Sequential:
    layers = [nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU()]
    return nn.Sequential(*layers, nn.Linear(hidden, out))


class UpperQ(nn.Module):
    """Q(observation features, subgoal) over the N items plus one extra choice."""

    def __init__(self, features: int, items: int, hidden: int) -> None:
        super().__init__()
        self.net = mlp(features, hidden, items + 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class LowerQ(nn.Module):
    """Q((agent cell, subgoal cell), action) over the five primitive actions."""

    def __init__(self, cells: int, hidden: int, embed: int = 32) -> None:
        super().__init__()
        self.pos = nn.Embedding(cells, embed)
        self.goal = nn.Embedding(cells, embed)
        self.net = mlp(2 * embed, hidden, 5)

    def forward(self, pos: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([self.pos(pos), self.goal(goal)], dim=-1))


class RND(nn.Module):
    """Random network distillation over cells: the bonus is the predictor's error."""

    def __init__(self, cells: int, embed: int = 32) -> None:
        super().__init__()
        self.target = nn.Sequential(nn.Embedding(cells, embed), nn.Linear(embed, embed))
        self.predictor = nn.Sequential(
            nn.Embedding(cells, embed), nn.Linear(embed, 64), nn.ReLU(), nn.Linear(64, embed)
        )
        for p in self.target.parameters():
            p.requires_grad_(False)

    def forward(self, cell: torch.Tensor) -> torch.Tensor:
        """(B,) squared prediction error, the novelty of each cell."""
        return (self.predictor(cell) - self.target(cell)).pow(2).mean(-1)


def masked(q: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    return q.masked_fill(~mask, NEG)
