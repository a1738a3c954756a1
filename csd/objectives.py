"""Skill-discovery objectives: encoder loss, Lagrangian constraint and intrinsic reward of Ours, LSD, METRA.

Notation, per transition (s, s′) collected under skill z, with Δφ = φ(s′) − φ(s), N the episode length
in policy steps and ε the slack:

=========  ==============================================  ====================  ===================
method     objective loss ℓ (minimised by φ)               distance d(s, s′)     intrinsic reward
=========  ==============================================  ====================  ===================
ours       SmoothL1_β(N·Δφ, z), summed over the d dims     ‖s′ − s‖              1 / (1 + σ·e)
lsd        −Δφᵀz                                           ‖s′ − s‖              Δφᵀz
metra      −Δφᵀz                                           1 (temporal)          Δφᵀz
=========  ==============================================  ====================  ===================

with the skill error e = ‖N·Δφ − z‖² (logged for every method). The constraint ‖Δφ‖ ≤ d(s, s′) enters
through a Lagrange multiplier λ, as in the public LSD/METRA code (METRA ``_update_loss_te``), written on
squares so that it is differentiable at Δφ = 0 (‖·‖ is not) with the same feasible set:

    c(s, s′)  = min(ε, d(s, s′)² − ‖Δφ‖²)                       (< 0 exactly where the constraint is violated)
    L_φ       = mean_B[ ℓ(Δφ, z) − sg(λ)·c(s, s′) ]            (encoder step; λ is seen detached)
    L_λ       = log λ · mean_B[ sg(c(s, s′)) ]                  (dual step, on log λ, after each encoder step)

∂L_λ/∂log λ = mean c: negative while the batch violates the constraint on average, so λ rises; once
every transition satisfies it, c = ε > 0 and λ decays. The min(ε, ·) stops φ from being rewarded for
slack beyond ε. λ is log-parameterised so it stays positive. Adam (the paper's optimiser) normalises
the dual step, so log λ moves by about the learning rate per step whatever the size of mean c; after a
stretch of violations, though, its second-moment memory (β₂ = 0.999, ~10³ steps) of those large
gradients makes the decay on c = ε very slow, as in the METRA code.

Norms. The paper writes full Euclidean norms, ‖Δφ‖ ≤ ‖s′ − s‖; the public LSD/METRA code uses
per-dimension means (``square(y − x).mean(dim=1)``), which turns the constraint into
‖Δφ‖²/d ≤ ‖s′ − s‖²/S, i.e. rescales the right side by √(d/S). Full L2 (``norm="l2"``) is the default
because it is the paper's constraint and the one its skill radius is chosen against (50 over 300 steps
= 0.17 per step, "the maximum magnitude achieved by LSD"); ``norm="mean"`` reproduces the code.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from csd.config import ObjectiveConfig


@dataclass(frozen=True)
class EncoderLoss:
    """The terms of one encoder step (all scalars but ``constraint``)."""

    total: torch.Tensor
    """L_φ, what the encoder optimiser minimises."""
    objective: torch.Tensor
    """mean ℓ, the objective part alone."""
    constraint: torch.Tensor
    """c(s, s′) = min(ε, d² − ‖Δφ‖²) per transition, float (B,); < 0 where violated."""


class Objective(ABC):
    """One skill-discovery method. All inputs are batches: Δφ, z float (B, d); s, s′ float (B, S).

    Args:
        cfg: the objective's configuration (σ, β, ε, norm).
        episode_length: N, policy steps per episode; scales Δφ to a whole-episode latent travel.
    """

    name: str

    def __init__(self, cfg: ObjectiveConfig, episode_length: int) -> None:
        if episode_length <= 0:
            raise ValueError(f"episode_length must be > 0, got {episode_length}")
        self.cfg = cfg
        self.episode_length = episode_length

    @abstractmethod
    def objective_loss(self, dphi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """ℓ per transition, float (B,)."""

    @abstractmethod
    def intrinsic_reward(self, dphi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The policy's intrinsic reward per transition, float (B,)."""

    @abstractmethod
    def distance_sq(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """d(s, s′)², the squared bound on the latent step, float (B,)."""

    def _sq(self, x: torch.Tensor) -> torch.Tensor:
        """‖x‖² over the last dim (``norm="l2"``) or its mean (``norm="mean"``), float (B,)."""
        sq = x.square()
        return sq.sum(dim=-1) if self.cfg.norm == "l2" else sq.mean(dim=-1)

    def skill_error(self, dphi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """e = ‖N·Δφ − z‖², float (B,) (always the full L2)."""
        return (self.episode_length * dphi - z).square().sum(dim=-1)

    def constraint(self, dphi: torch.Tensor, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """c = min(ε, d(s, s′)² − ‖Δφ‖²), float (B,); negative exactly where ‖Δφ‖ > d(s, s′)."""
        return torch.clamp(self.distance_sq(state, next_state) - self._sq(dphi), max=self.cfg.slack)

    def encoder_loss(
        self, dphi: torch.Tensor, z: torch.Tensor, state: torch.Tensor, next_state: torch.Tensor, lam: torch.Tensor
    ) -> EncoderLoss:
        """L_φ = mean[ℓ − sg(λ)·c]; ``lam`` is the current multiplier (a scalar; detached here)."""
        objective = self.objective_loss(dphi, z).mean()
        c = self.constraint(dphi, state, next_state)
        return EncoderLoss(total=objective - lam.detach() * c.mean(), objective=objective, constraint=c)


class Ours(Objective):
    """Norm matching: N·Δφ should equal z, in direction and magnitude."""

    name = "ours"

    def objective_loss(self, dphi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        err = F.smooth_l1_loss(self.episode_length * dphi, z, beta=self.cfg.smooth_l1_beta, reduction="none")
        return err.sum(dim=-1)

    def intrinsic_reward(self, dphi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return 1.0 / (1.0 + self.cfg.sigma * self.skill_error(dphi, z))

    def distance_sq(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        return self._sq(next_state - state)


class LSD(Objective):
    """Lipschitz-constrained skill discovery: maximise Δφᵀz under a Euclidean bound."""

    name = "lsd"

    def objective_loss(self, dphi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return -(dphi * z).sum(dim=-1)

    def intrinsic_reward(self, dphi: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return (dphi * z).sum(dim=-1)

    def distance_sq(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        return self._sq(next_state - state)


class METRA(LSD):
    """LSD's objective under the temporal distance: one step costs 1, ‖Δφ‖ ≤ 1."""

    name = "metra"

    def distance_sq(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        return torch.ones(state.shape[0], dtype=state.dtype, device=state.device)


_OBJECTIVES: dict[str, type[Objective]] = {cls.name: cls for cls in (Ours, LSD, METRA)}


def make_objective(cfg: ObjectiveConfig, episode_length: int) -> Objective:
    """The objective of ``cfg.method``."""
    if cfg.method not in _OBJECTIVES:
        raise ValueError(f"ObjectiveConfig.method: unknown method {cfg.method!r}; known: {', '.join(_OBJECTIVES)}")
    return _OBJECTIVES[cfg.method](cfg, episode_length)


class LagrangeMultiplier(nn.Module):
    """λ > 0, stored as log λ and trained by Adam on L_λ = log λ · mean c (see the module docstring).

    Args:
        init: λ at the start (the paper: 30).
        lr: Adam learning rate on log λ (the paper: 1e-4).
        device: where log λ lives.
    """

    def __init__(self, init: float, lr: float, device: str | torch.device = "cpu") -> None:
        super().__init__()
        if init <= 0:
            raise ValueError(f"Lagrange multiplier init must be > 0 (it is log-parameterised), got {init}")
        self.log_lambda = nn.Parameter(torch.tensor(math.log(init), dtype=torch.float32, device=device))
        self.optimizer = torch.optim.Adam([self.log_lambda], lr=lr)

    @property
    def value(self) -> torch.Tensor:
        """λ, detached (a scalar tensor)."""
        return self.log_lambda.detach().exp()

    def step(self, mean_constraint: torch.Tensor) -> None:
        """One dual step given mean c over the batch (over all ranks, when distributed)."""
        loss = self.log_lambda * mean_constraint.detach()
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
