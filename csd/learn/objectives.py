"""Skill-discovery objectives: the encoder, its loss, its constraint and the intrinsic reward of every method
of the paper's comparisons.

Ours, LSD and METRA. Per transition (s, s′) collected under skill z, with Δφ = φ(s′) − φ(s), N the
episode length in policy steps and ε the slack:

=========  ==============================================  ====================  ===================
method     objective loss ℓ (minimised by φ)               distance d(s, s′)     intrinsic reward
=========  ==============================================  ====================  ===================
ours       SmoothL1_β(N·Δφ, z), summed over the d dims     ‖s′ − s‖              1 / (1 + σ·e)
lsd        −Δφᵀz                                           ‖s′ − s‖              Δφᵀz
metra      −Δφᵀz                                           1 (temporal)          Δφᵀz
=========  ==============================================  ====================  ===================

with the skill error e = ‖N·Δφ − z‖² (logged). The constraint ‖Δφ‖ ≤ d(s, s′) enters through a Lagrange
multiplier λ, as in the public LSD/METRA code (METRA ``_update_loss_te``), written on squares so that it
is differentiable at Δφ = 0 (‖·‖ is not) with the same feasible set:

    c(s, s′)  = min(ε, d(s, s′)² − ‖Δφ‖²)                       (< 0 exactly where the constraint is violated)
    L_φ       = mean_B[ ℓ(Δφ, z) − sg(λ)·c(s, s′) ]            (encoder step; λ is seen detached)
    L_λ       = log λ · mean_B[ sg(c(s, s′)) ]                  (dual step, on log λ, after each encoder step)

∂L_λ/∂log λ = mean c: λ rises while the batch violates the constraint on average and decays once every
transition satisfies it (c = ε > 0); the min(ε, ·) stops φ from being rewarded for slack beyond ε, and
log λ keeps λ positive. Adam (the paper's optimiser) moves log λ by about the learning rate per step
whatever the size of mean c, but after a stretch of violations its second-moment memory (β₂ = 0.999)
of those large gradients makes the decay on c = ε slow, as in the METRA code.

With ``lipschitz="spectral"`` (Ours, LSD) φ is spectrally normalised instead (:class:`csd.learn.encoder.SkillEncoder`),
as the public LSD code does: the bound holds by construction, L_φ = mean ℓ, λ is not stepped, and c is
only logged (it is then never negative).

Norms. The paper writes full Euclidean norms, ‖Δφ‖ ≤ ‖s′ − s‖; the public LSD/METRA code uses
per-dimension means (``square(y − x).mean(dim=1)``), which turns the constraint into
‖Δφ‖²/d ≤ ‖s′ − s‖²/S, i.e. rescales the right side by √(d/S). Full L2 (``norm="l2"``) is the default
because it is the paper's constraint, which its skill radius (``SkillConfig.skill_radius`` over an episode, "the
maximum magnitude achieved by LSD") is chosen against; ``norm="mean"`` reproduces the code.
s and s′ here are the columns the encoder reads (``SkillConfig.encoder_input``).

The skill-discovery parts of ASE, CASSI and DOMiNiC, without motion data, imitation objective or
pretrained policy (the paper's XY-coverage comparison); none has a latent-distance constraint:

=========  =============================  ==============================  ==================================
method     skills                         encoder, loss                   intrinsic reward
=========  =============================  ==============================  ==================================
ase        z uniform on the unit sphere   μ(s, s′) = unit(MLP(s, s′)),    max(0, μᵀz)
                                          ℓ = −μᵀz
cassi      K one-hot                      M discriminators q_m(z | s′),   mean_m log q_m(z | s′) − log(1/K)
                                          ℓ = mean_m CE(q_m, z)           + w·[H(q̄) − mean_m H(q_m)]
dominic    K one-hot                      features φ(s′) (raw columns),   φ(s′)ᵀ(ψ_k − ψ_j)·f(‖ψ_k − ψ_j‖),
                                          ψ_k ← ψ_k + α·(mean φ − ψ_k)    j the skill nearest to k
=========  =============================  ==============================  ==================================

* ASE (Peng et al. 2022; nv-tlabs/ASE ``ase_agent.py``): the encoder is a von Mises–Fisher q(z | s, s′)
  with unit mean μ, log q = κ·μᵀz + const, so its log-likelihood is ∝ μᵀz. The encoder loss and the
  reward are those of ``_enc_loss`` (−μᵀz, no weight decay or gradient penalty: both are 0 in its
  configs) and ``_calc_enc_rewards`` (clamped at 0, scale 1). ASE's ``_diversity_loss`` is left out: it
  belongs to the low-level policy's imitation training, and the paper's ASE row names only the vMF objective.
* CASSI (Li et al. 2023) is DIAYN-style, log q(z | s) − log p(z) with p(z) = 1/K, with DISDAIN's
  (Strouse et al. 2021) bonus: the entropy of the ensemble's mean prediction q̄ minus the members' mean
  entropy, their disagreement, large on states the members have not learnt to agree on. The skill part is
  the members' mean log q, as in the public rsl-rl DIAYN/DISDAIN code (Cathomen 2025).
* DOMiNiC (Cheng et al. 2024) on DOMiNO's (Zahavy et al. 2022) diversity: ψ_k is skill k's average
  feature, the diversity ½ Σ_k ‖ψ_k − ψ_j(k)‖² to the nearest other skill j(k), and its policy gradient
  the reward φ(s′)ᵀ(ψ_k − ψ_j(k)). With ``diversity_l0`` > 0 the Van der Waals factor f(ℓ) = 1 − (ℓ/l0)³
  turns repulsion into attraction beyond l0; at 0, f = 1. The features are not normalised (the paper's
  version), so skills gain by making them large. ψ moves once per encoder mini-batch, by rate α towards
  the mean features each skill visited in it.

``skill_error`` (logged) is e for Ours/LSD/METRA, 1 − μᵀz for ASE, and the fraction of transitions whose
skill the method would not recognise: the ensemble's argmax for CASSI, the nearest ψ for DOMiNiC.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from csd.config import ObjectiveConfig, SkillConfig
from csd.env.skills import NORMAL_RADIUS, SkillPrior
from csd.learn.encoder import Discriminators, SkillEncoder, SuccessorFeatures

Reduce = Callable[[torch.Tensor], torch.Tensor]
"""Sums a tensor over the ranks of a multi-GPU run, in place (the identity on one process)."""


@dataclass(frozen=True)
class EncoderLoss:
    """The terms of one encoder step (all scalars but ``constraint``)."""

    total: torch.Tensor
    """L_φ, what the encoder optimiser minimises (no gradient when the method trains nothing by gradient)."""
    objective: torch.Tensor
    """mean ℓ, the objective part alone."""
    constraint: torch.Tensor
    """c(s, s′) = min(ε, d² − ‖Δφ‖²) per transition, float (B,); < 0 where violated (0 without a constraint)."""


class Objective(ABC):
    """One skill-discovery method. Batches: s, s′ float (B, S); z float (B, width of z); ``y`` is what the
    method's encoder makes of a transition (:meth:`embed`), Δφ float (B, d) unless a method says otherwise.

    Class attributes: ``native_prior`` (the skill distribution of ``skill_prior="native"``),
    ``own_prior`` (the method draws from its native prior under either setting), ``has_constraint``
    (the latent-distance constraint), ``latent_space`` (φ maps states into a space whose displacements are
    the skills, so goal tracking can invert it).

    Args:
        cfg: the objective's configuration.
        episode_length: N, policy steps per episode; scales Δφ to a whole-episode latent travel.
    """

    name: str
    native_prior = "disc"
    own_prior = False
    has_constraint = True
    latent_space = True

    def __init__(self, cfg: ObjectiveConfig, episode_length: int) -> None:
        if episode_length <= 0:
            raise ValueError(f"episode_length must be > 0, got {episode_length}")
        self.cfg = cfg
        self.episode_length = episode_length

    @property
    def constrained(self) -> bool:
        """Whether the encoder step carries the λ-weighted constraint and λ is stepped."""
        return self.has_constraint and self.cfg.lipschitz == "dual"

    @property
    def graphable(self) -> bool:
        """Whether the fast path may capture this method's encoder step as a CUDA graph."""
        return self.name in ("ours", "lsd", "metra") and self.cfg.lipschitz == "dual"

    def build_encoder(self, state_dim: int, width: int, skill: SkillConfig, columns: tuple[int, int] | None,
                      device: str | torch.device = "cpu") -> nn.Module:
        """The method's encoder, on ``device``, for states of width S and skills of ``width`` columns."""
        return SkillEncoder(state_dim, width, skill.encoder_hidden, columns,
                            spectral=self.cfg.lipschitz == "spectral", activation=skill.encoder_activation).to(device)

    def embed(self, encoder: nn.Module, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """What rewards and losses read of a transition: Δφ, float (B, d)."""
        return encoder.transition(state, next_state)

    @abstractmethod
    def objective_loss(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """ℓ per transition, float (B,)."""

    @abstractmethod
    def intrinsic_reward(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The policy's intrinsic reward per transition, float (B,)."""

    def distance_sq(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """d(s, s′)², the squared bound on the latent step, float (B,)."""
        return self._sq(next_state - state)

    def _sq(self, x: torch.Tensor) -> torch.Tensor:
        """‖x‖² over the last dim (``norm="l2"``) or its mean (``norm="mean"``), float (B,)."""
        sq = x.square()
        return sq.sum(dim=-1) if self.cfg.norm == "l2" else sq.mean(dim=-1)

    def skill_error(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """e = ‖N·Δφ − z‖², float (B,) (always the full L2)."""
        return (self.episode_length * y - z).square().sum(dim=-1)

    def constraint(self, dphi: torch.Tensor, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """c = min(ε, d(s, s′)² − ‖Δφ‖²), float (B,); negative exactly where ‖Δφ‖ > d(s, s′)."""
        return torch.clamp(self.distance_sq(state, next_state) - self._sq(dphi), max=self.cfg.slack)

    def encoder_loss(
        self, y: torch.Tensor, z: torch.Tensor, state: torch.Tensor, next_state: torch.Tensor, lam: torch.Tensor
    ) -> EncoderLoss:
        """L_φ = mean[ℓ − sg(λ)·c]; ``lam`` is the current multiplier (a scalar; detached here). s, s′ are the
        columns the encoder reads."""
        objective = self.objective_loss(y, z).mean()
        if not self.has_constraint:
            return EncoderLoss(total=objective, objective=objective, constraint=z.new_zeros(z.shape[0]))
        c = self.constraint(y, state, next_state)
        total = objective - lam.detach() * c.mean() if self.constrained else objective
        return EncoderLoss(total=total, objective=objective, constraint=c)

    def after_step(self, encoder: nn.Module, y: torch.Tensor, z: torch.Tensor, reduce: Reduce) -> None:
        """State the method updates after each encoder step by other means than its optimiser (none here)."""


class Ours(Objective):
    """Norm matching: N·Δφ should equal z, in direction and magnitude."""

    name = "ours"

    def objective_loss(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        err = F.smooth_l1_loss(self.episode_length * y, z, beta=self.cfg.smooth_l1_beta, reduction="none")
        return err.sum(dim=-1)

    def intrinsic_reward(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return 1.0 / (1.0 + self.cfg.sigma * self.skill_error(y, z))


class LSD(Objective):
    """Lipschitz-constrained skill discovery: maximise Δφᵀz under a Euclidean bound; natively z ~ N(0, I)."""

    name = "lsd"
    native_prior = "normal"

    def objective_loss(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return -(y * z).sum(dim=-1)

    def intrinsic_reward(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return (y * z).sum(dim=-1)


class METRA(LSD):
    """LSD's objective under the temporal distance: one step costs 1, ‖Δφ‖ ≤ 1; natively z on the unit sphere."""

    name = "metra"
    native_prior = "sphere"

    def distance_sq(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        return torch.ones(state.shape[0], dtype=state.dtype, device=state.device)


class _Unconstrained(Objective):
    """A method of another family: its own prior always, no latent-distance constraint, no latent space; its
    encoder reads s′ alone unless it says otherwise."""

    own_prior = True
    has_constraint = False
    latent_space = False

    def embed(self, encoder: nn.Module, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        return encoder(next_state)


class ASE(_Unconstrained):
    """ASE's skill discovery: y = μ(s, s′), the unit mean of a vMF encoder on the transition."""

    name = "ase"
    native_prior = "sphere"

    def build_encoder(self, state_dim: int, width: int, skill: SkillConfig, columns: tuple[int, int] | None,
                      device: str | torch.device = "cpu") -> nn.Module:
        return SkillEncoder(state_dim, width, skill.encoder_hidden, columns, pair=True,
                            activation=skill.encoder_activation).to(device)

    def embed(self, encoder: nn.Module, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        return F.normalize(encoder.transition(state, next_state), dim=-1)

    def objective_loss(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return -(y * z).sum(dim=-1)

    def intrinsic_reward(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return (y * z).sum(dim=-1).clamp_min(0.0)

    def skill_error(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return 1.0 - (y * z).sum(dim=-1)


class CASSI(_Unconstrained):
    """CASSI's skill discovery with DISDAIN: y = the M discriminators' logits of s′, float (M, B, K)."""

    name = "cassi"
    native_prior = "categorical"

    def build_encoder(self, state_dim: int, width: int, skill: SkillConfig, columns: tuple[int, int] | None,
                      device: str | torch.device = "cpu") -> nn.Module:
        return Discriminators(state_dim, width, self.cfg.ensemble_size, skill.encoder_hidden, columns,
                              skill.encoder_activation).to(device)

    @staticmethod
    def _log_q(y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """log q_m(z | s′) of each member, float (M, B)."""
        return (F.log_softmax(y, dim=-1) * z).sum(dim=-1)

    @staticmethod
    def disagreement(y: torch.Tensor) -> torch.Tensor:
        """DISDAIN's H(mean_m q_m) − mean_m H(q_m), float (B,), ≥ 0 (the entropy is concave)."""
        log_p = F.log_softmax(y, dim=-1)
        mean_entropy = -(log_p.exp() * log_p).sum(dim=-1).mean(dim=0)
        log_mean = torch.logsumexp(log_p, dim=0) - math.log(y.shape[0])
        return -(log_mean.exp() * log_mean).sum(dim=-1) - mean_entropy

    def objective_loss(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return -self._log_q(y, z).mean(dim=0)

    def intrinsic_reward(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        skill = self._log_q(y, z).mean(dim=0) + math.log(z.shape[-1])
        return skill + self.cfg.disdain_weight * self.disagreement(y)

    def skill_error(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return (F.softmax(y, dim=-1).mean(dim=0).argmax(dim=-1) != z.argmax(dim=-1)).float()


class DOMiNiC(_Unconstrained):
    """DOMiNiC's diversity of successor features: y = φ(s′), the raw features, float (B, F)."""

    name = "dominic"
    native_prior = "categorical"
    psi: torch.Tensor
    """ψ, float (K, F): its encoder's (bound by :meth:`build_encoder`), written in place by :meth:`after_step` and
    by loading a state dict."""

    def build_encoder(self, state_dim: int, width: int, skill: SkillConfig, columns: tuple[int, int] | None,
                      device: str | torch.device = "cpu") -> nn.Module:
        encoder = SuccessorFeatures(state_dim, width, columns).to(device)
        self.psi = encoder.psi
        return encoder

    @staticmethod
    def nearest(psi: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per skill k: ψ_k − ψ_j(k) towards the nearest other skill j(k), float (K, F), and its length (K,)."""
        distance = torch.cdist(psi, psi)
        distance = distance + torch.diag(torch.full_like(distance[0], math.inf))
        away = psi - psi[distance.argmin(dim=1)]
        return away, torch.linalg.vector_norm(away, dim=1)

    def _direction(self) -> torch.Tensor:
        """(ψ_k − ψ_j(k))·f(ℓ_k), float (K, F)."""
        away, length = self.nearest(self.psi)
        if self.cfg.diversity_l0 > 0:
            away = away * (1.0 - (length / self.cfg.diversity_l0) ** 3)[:, None]
        return away

    def objective_loss(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        _, length = self.nearest(self.psi)
        return -0.5 * (z @ length.square())

    def intrinsic_reward(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return (y * (z @ self._direction())).sum(dim=-1)

    def skill_error(self, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return (torch.cdist(y, self.psi).argmin(dim=-1) != z.argmax(dim=-1)).float()

    def after_step(self, encoder: nn.Module, y: torch.Tensor, z: torch.Tensor, reduce: Reduce) -> None:
        """ψ_k ← ψ_k + α·(mean of the batch's φ under skill k − ψ_k), for the skills the batch holds."""
        sums = reduce(torch.cat((z.t() @ y, z.sum(dim=0)[:, None]), dim=1))
        count = sums[:, -1:]
        mean = sums[:, :-1] / count.clamp_min(1.0)
        with torch.no_grad():
            psi = self.psi
            psi.copy_(torch.where(count > 0, psi + self.cfg.successor_feature_rate * (mean - psi), psi))


_OBJECTIVES: dict[str, type[Objective]] = {cls.name: cls for cls in (Ours, LSD, METRA, ASE, CASSI, DOMiNiC)}


def objective_class(method: str) -> type[Objective]:
    """The class of ``method``."""
    if method not in _OBJECTIVES:
        raise ValueError(f"ObjectiveConfig.method: unknown method {method!r}; known: {', '.join(_OBJECTIVES)}")
    return _OBJECTIVES[method]


def make_objective(cfg: ObjectiveConfig, episode_length: int) -> Objective:
    """The objective of ``cfg.method``."""
    return objective_class(cfg.method)(cfg, episode_length)


def skill_prior(skill: SkillConfig, method: str) -> SkillPrior:
    """The skill distribution of a run of ``method``: the disc of radius R (``skill.skill_prior="paper"``) or
    the method's own (``"native"``; ASE, CASSI and DOMiNiC always)."""
    cls = objective_class(method)
    distribution = cls.native_prior if cls.own_prior or skill.skill_prior == "native" else "disc"
    if distribution == "categorical":
        return SkillPrior("categorical", skill.num_skills, 1.0)
    radius = {"disc": skill.skill_radius, "sphere": 1.0, "normal": NORMAL_RADIUS[skill.skill_dim]}[distribution]
    return SkillPrior(distribution, skill.skill_dim, radius)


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
