"""Skill distributions p(z) and the env's skill hook.

* ``disc``: uniform in a disc (d = 2) or a ball (d = 3) of radius R, the paper's prior for every method.
  Uniform by area/volume means the radius has the CDF P(r ≤ ρ) = (ρ/R)^d, so r = R·u^{1/d} with
  u ~ U(0, 1); the direction is uniform on the unit sphere (a normalised standard normal). Drawing
  r = R·u instead would crowd the skills towards the centre (density ∝ 1/r in the disc) and starve
  the large-magnitude skills that the method has to learn.
* ``sphere``: uniform on the unit circle (d = 2) or sphere (d = 3), a normalised standard normal:
  METRA's continuous skills (``unit_length`` options in its public code) and ASE's latents
  (``sample_latents`` in nv-tlabs/ASE).
* ``normal``: z ~ N(0, I), LSD's continuous skills (``np.random.randn`` options in seohongpark/LSD).
* ``categorical``: one of K skills, uniformly, as a one-hot row of width K (CASSI, DOMiNiC).

Two skill hooks: :class:`SkillSampler` draws from a prior (training), :class:`SkillWriter` writes the skills
it is given (what :meth:`csd.env.contract.SkillEnv.set_skills` installs for evaluation).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
import torch.nn.functional as F

SkillHook = Callable[[torch.Tensor, torch.Tensor], None]
"""An env's skill hook, ``hook(reset_mask, z)``: writes new skills into ``z`` (N, d) in place where
``reset_mask`` (N,) bool is set (docs/ARCHITECTURE.md, the env contract)."""

SKILL_DIMS = (2, 3)
DISTRIBUTIONS = ("disc", "sphere", "normal", "categorical")
NORMAL_RADIUS = {2: math.sqrt(-2.0 * math.log(0.05)), 3: 2.7954834829151074}
"""The radius within which 95 % of N(0, I) skills lie (√ of the χ²_d 0.95 quantile), per dimension."""


def _unit(x: torch.Tensor) -> torch.Tensor:
    # A normal draw of exactly zero length has probability zero, but the clamp keeps 0/0 out for good.
    return x / torch.linalg.norm(x, dim=1, keepdim=True).clamp_min(1e-12)


@dataclass(frozen=True)
class SkillPrior:
    """A run's p(z), checked once here for every sampler of it.

    Attributes:
        distribution: one of :data:`DISTRIBUTIONS`.
        width: the width of z (d, or K for ``categorical``).
        radius: the scale of the skills, what evaluation patterns and goal skills are bounded by: R of the
            disc, 1 for the sphere and the one-hot skills, :data:`NORMAL_RADIUS` for the normal.
    """

    distribution: str
    width: int
    radius: float

    def __post_init__(self) -> None:
        if self.distribution not in DISTRIBUTIONS:
            raise ValueError(f"SkillPrior.distribution: unknown {self.distribution!r}; known: {', '.join(DISTRIBUTIONS)}")
        if self.discrete and self.width < 2:
            raise ValueError(f"SkillPrior.width (the number of skills) must be >= 2, got {self.width}")
        if not self.discrete and self.width not in SKILL_DIMS:
            raise ValueError(f"SkillPrior.width (skill_dim) must be one of {SKILL_DIMS}, got {self.width}")
        if self.radius <= 0:
            raise ValueError(f"SkillPrior.radius must be > 0, got {self.radius}")

    @property
    def discrete(self) -> bool:
        return self.distribution == "categorical"

    def sample(self, count: int, generator: torch.Generator, device: str | torch.device) -> torch.Tensor:
        """``count`` skills, float32 (count, width). ``generator`` must live on ``device`` (torch draws on the
        generator's device)."""
        if self.discrete:
            index = torch.randint(self.width, (count,), generator=generator, device=device)
            return F.one_hot(index, self.width).float()
        direction = torch.randn(count, self.width, generator=generator, device=device)
        if self.distribution == "normal":
            return direction
        direction = _unit(direction)
        if self.distribution == "sphere":
            return direction
        u = torch.rand(count, 1, generator=generator, device=device)
        return direction * (self.radius * u.pow(1.0 / self.width))


class SkillSampler:
    """The env's skill hook: ``sampler(reset_mask, z)`` redraws ``z`` in place where ``reset_mask`` is set.

    Draws happen for every world and are then selected by the mask, so the random stream (and the
    CUDA work) does not depend on how many worlds reset: no host synchronisation, no index lists.

    Args:
        skill_dim: the width of z: 2 or 3 for the continuous distributions, K for ``categorical``.
        radius: R, the radius of the disc/ball [skill units].
        seed: seed of the sampler's own ``torch.Generator``.
        device: the env's device; the generator lives there.
        distribution: one of :data:`DISTRIBUTIONS`.
    """

    def __init__(self, skill_dim: int, radius: float, seed: int, device: str | torch.device,
                 distribution: str = "disc") -> None:
        self.prior = SkillPrior(distribution, skill_dim, float(radius))
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    @classmethod
    def of(cls, prior: SkillPrior, seed: int, device: str | torch.device) -> SkillSampler:
        """The sampler of ``prior``."""
        return cls(prior.width, prior.radius, seed, device, prior.distribution)

    def __call__(self, reset_mask: torch.Tensor, z: torch.Tensor) -> None:
        """Write new skills into ``z`` (float (N, d), in place) for the worlds where ``reset_mask`` (bool (N,)) is set."""
        width = self.prior.width
        if z.ndim != 2 or z.shape[1] != width:
            raise ValueError(f"skill buffer must have shape (N, {width}), got {tuple(z.shape)}")
        if reset_mask.shape != z.shape[:1]:
            raise ValueError(f"reset_mask must have shape ({z.shape[0]},), got {tuple(reset_mask.shape)}")
        fresh = self.prior.sample(z.shape[0], self.generator, self.device).to(z.dtype)
        z.copy_(torch.where(reset_mask[:, None].to(torch.bool), fresh, z))

    def state_dict(self) -> dict:
        """The generator state, so a resumed run draws the same skills."""
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        # A checkpoint loaded with map_location onto a GPU carries the state there; generators take a CPU ByteTensor.
        self.generator.set_state(state["generator"].cpu())


class SkillWriter:
    """Skill hook that writes the skills it holds (``self.z``, (N, d)) into the env's z for the masked worlds.

    Installed (by ``SkillEnv.set_skills``), it writes all worlds and the observations are re-packed at once,
    which is how an evaluation sets z every step without resetting a world; worlds that reset
    mid-rollout get the same skills again.
    """

    def __init__(self, z: torch.Tensor) -> None:
        self.z = z

    def __call__(self, reset_mask: torch.Tensor, z: torch.Tensor) -> None:
        z.copy_(torch.where(reset_mask[:, None].to(torch.bool), self.z.to(z.dtype), z))
