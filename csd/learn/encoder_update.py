"""The skill module's own training, as :class:`csd.learn.skill_ppo.SkillPPO` runs it after each PPO update: the encoder
φ and the Lagrange multiplier λ on the rollout's transitions (s, s′, z).

``encoder_epochs × encoder_mini_batches`` steps, a fresh permutation per epoch; each step is an encoder
step, a dual step on λ where the method has one, and the method's own update (DOMiNiC's successor
features) (see :mod:`csd.learn.objectives`). On the stock path every step runs eagerly and the means are read
back at the end; on the fast path the steps are a :class:`csd.learn.sync_free.MiniBatchStep` (replayed as a
CUDA graph where the method's step can be captured, ``Objective.graphable``) and the means stay on the
device until the update's closing read-back.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from rsl_rl.utils import reduce_gradients_in_buckets
from torch import nn

from csd.config import ObjectiveConfig
from csd.learn.objectives import LagrangeMultiplier, Objective
from csd.learn.sync_free import MiniBatchStep, fused_adam

ENCODER_LOGS = ("encoder", "encoder_objective", "constraint", "constraint_violation", "skill_error", "skill_sq")
"""The means an encoder update logs, in the order of its device sums (and ``lambda`` and ``skill_error_ratio``
after the update). ``skill_sq`` is the mean ‖z‖² of the same transitions, the skill error of a φ that ignores
the motion: episodes that end early drop their skills' later steps, so where large skills fall, the mean skill
error falls below R²/2 with φ constant; ``skill_error_ratio`` (skill_error / skill_sq) stays at 1 then."""


class EncoderUpdate:
    """Trains ``encoder`` and ``lagrange`` by ``objective``.

    Args:
        objective, cfg: the method and its settings (learning rates, epochs, mini-batches).
        encoder, lagrange: φ and λ; λ's optimiser is ``lagrange.optimizer``, φ's is :attr:`optimizer`.
        state_dim: the width S of s and s′ in the rows of (s, s′, z).
        world_size, bucket_mb: under multi-GPU training the ranks' gradients and mean constraint are
            all-reduced per step (``world_size`` 1: one process).
    """

    def __init__(self, objective: Objective, cfg: ObjectiveConfig, encoder: nn.Module, lagrange: LagrangeMultiplier,
                 state_dim: int, device: str, world_size: int = 1, bucket_mb: float = 0.0) -> None:
        self.objective, self.cfg, self.encoder, self.lagrange = objective, cfg, encoder, lagrange
        self.optimizer = torch.optim.Adam(encoder.parameters(), lr=cfg.encoder_lr)
        self.state_dim = state_dim
        self.world_size, self.bucket_mb = world_size, bucket_mb
        # Device sums over an update's mini-batches: ENCODER_LOGS.
        self.sums = torch.zeros(len(ENCODER_LOGS), device=device)
        self.minibatch: MiniBatchStep | None = None

    def make_fast(self, graph: bool) -> None:
        """Take the fast path: fused Adam for φ and λ (``graph``: capturable, and the steps captured where the
        method allows)."""
        self.optimizer = fused_adam(self.encoder.parameters(), self.cfg.encoder_lr, graph)
        # λ's own optimiser, replaced by a fused one: its step is part of the encoder's mini-batch step.
        self.lagrange.optimizer = fused_adam([self.lagrange.log_lambda], self.cfg.lambda_lr, graph)
        self.minibatch = MiniBatchStep(
            self.step,
            [*self.encoder.parameters(), self.lagrange.log_lambda],
            [self.optimizer, self.lagrange.optimizer],
            [self.sums],
            # The other methods' encoder steps run eagerly, uncaptured (see Objective.graphable).
            graph and self.objective.graphable,
        )

    @property
    def graphed(self) -> bool:
        """Whether the fast path's steps replay as CUDA graphs."""
        return self.minibatch is not None and self.minibatch.graphed

    def run(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> dict[str, float]:
        """The stock update: every step eager; the means of :data:`ENCODER_LOGS` and ``lambda``, read back."""
        means = self.epochs(states, next_states, skills, lambda data, index: self.step(data[index]))
        return self.logs(means.tolist(), self.lagrange.value.item())

    def queue(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor) -> torch.Tensor:
        """The fast update, queued without a host sync (and graphed where it can be); the means of
        :data:`ENCODER_LOGS` as a device tensor, for :meth:`logs` after the update's read-back."""
        return self.epochs(states, next_states, skills, self.minibatch)

    def epochs(self, states: torch.Tensor, next_states: torch.Tensor, skills: torch.Tensor,
               step: Callable[[torch.Tensor, torch.Tensor], None]) -> torch.Tensor:
        """``encoder_epochs`` × ``encoder_mini_batches`` calls of ``step(data, index)`` on rows of (s, s′, z),
        a fresh permutation per epoch; the means of :data:`ENCODER_LOGS` as a device tensor."""
        cfg = self.cfg
        batch, m = states.shape[0], cfg.encoder_mini_batches
        if not 1 <= m <= batch:
            raise ValueError(f"ObjectiveConfig.encoder_mini_batches must be in [1, {batch}], got {m}")
        data = torch.cat((states, next_states, skills), dim=1)
        self.sums.zero_()
        for _ in range(cfg.encoder_epochs):
            order = torch.randperm(batch, device=data.device)
            for i in range(m):
                step(data, order[i * batch // m : (i + 1) * batch // m])
        return self.sums / (cfg.encoder_epochs * m)

    def step(self, batch: torch.Tensor) -> None:
        """One encoder step and one dual step on rows of (s, s′, z); gradients and the mean constraint
        are all-reduced when multi-GPU (the stock path only: the fast path is single-GPU)."""
        width = self.state_dim
        s, s_next, z = batch[:, :width], batch[:, width : 2 * width], batch[:, 2 * width :]
        y = self.objective.embed(self.encoder, s, s_next)
        columns = self.encoder.select
        terms = self.objective.encoder_loss(y, z, columns(s), columns(s_next), self.lagrange.value)
        if terms.total.requires_grad:  # DOMiNiC trains nothing by gradient
            self.optimizer.zero_grad()
            terms.total.backward()
            if self.world_size > 1:
                reduce_gradients_in_buckets(self.encoder.parameters(), self.world_size, self.bucket_mb)
            self.optimizer.step()
        mean_constraint = self._all_reduce(terms.constraint.mean().detach())
        if self.world_size > 1:
            mean_constraint /= self.world_size
        if self.objective.constrained:
            self.lagrange.step(mean_constraint)
        self.objective.after_step(self.encoder, y.detach(), z, self._all_reduce)
        self.sums += torch.stack((
            terms.total.detach(),
            terms.objective.detach(),
            mean_constraint,
            (terms.constraint < 0).float().mean(),
            self.objective.skill_error(y.detach(), z).mean(),
            z.square().sum(dim=-1).mean(),
        ))

    def _all_reduce(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` summed over the ranks, in place (unchanged on one process)."""
        if self.world_size > 1:
            torch.distributed.all_reduce(x, op=torch.distributed.ReduceOp.SUM)
        return x

    @staticmethod
    def logs(means: list[float], lam: float) -> dict[str, float]:
        """The update's log (``ENCODER_LOGS`` and ``lambda``); a non-finite one raises FloatingPointError."""
        for name, value in zip(ENCODER_LOGS, means, strict=True):
            if not math.isfinite(value):
                raise FloatingPointError(f"encoder {name} is {value}; refusing to continue (nothing was saved)")
        if not math.isfinite(lam):
            raise FloatingPointError(f"Lagrange multiplier is {lam}; refusing to continue (nothing was saved)")
        logs = dict(zip(ENCODER_LOGS, means))
        return logs | {"lambda": lam, "skill_error_ratio": logs["skill_error"] / max(logs["skill_sq"], 1e-12)}
