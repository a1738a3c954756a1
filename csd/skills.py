"""The skill distribution p(z): uniform in a disc (d = 2) or a ball (d = 3) of radius R.

Uniform by area/volume means the radius has the CDF P(r ≤ ρ) = (ρ/R)^d, so r = R·u^{1/d} with
u ~ U(0, 1); the direction is uniform on the unit sphere (a normalised standard normal). Drawing
r = R·u instead would crowd the skills towards the centre (density ∝ 1/r in the disc) and starve
the large-magnitude skills that the method has to learn.
"""

from __future__ import annotations

import torch

SKILL_DIMS = (2, 3)


def sample_skills(count: int, skill_dim: int, radius: float, generator: torch.Generator, device: str | torch.device) -> torch.Tensor:
    """``count`` skills uniform in the ``skill_dim``-ball of ``radius``; float32 (count, skill_dim).

    ``generator`` must live on ``device`` (torch draws on the generator's device).
    """
    if skill_dim not in SKILL_DIMS:
        raise ValueError(f"skill_dim must be one of {SKILL_DIMS}, got {skill_dim}")
    if radius <= 0:
        raise ValueError(f"skill radius must be > 0, got {radius}")
    direction = torch.randn(count, skill_dim, generator=generator, device=device)
    # A normal draw of exactly zero length has probability zero, but the clamp keeps 0/0 out for good.
    direction = direction / torch.linalg.norm(direction, dim=1, keepdim=True).clamp_min(1e-12)
    u = torch.rand(count, 1, generator=generator, device=device)
    return direction * (radius * u.pow(1.0 / skill_dim))


class SkillSampler:
    """The env's skill hook: ``sampler(reset_mask, z)`` redraws ``z`` in place where ``reset_mask`` is set.

    Draws happen for every world and are then selected by the mask, so the random stream (and the
    CUDA work) does not depend on how many worlds reset: no host synchronisation, no index lists.

    Args:
        skill_dim: 2 (disc) or 3 (ball).
        radius: R, the radius of the disc/ball [skill units].
        seed: seed of the sampler's own ``torch.Generator``.
        device: the env's device; the generator lives there.
    """

    def __init__(self, skill_dim: int, radius: float, seed: int, device: str | torch.device) -> None:
        if skill_dim not in SKILL_DIMS:
            raise ValueError(f"SkillSampler.skill_dim must be one of {SKILL_DIMS}, got {skill_dim}")
        if radius <= 0:
            raise ValueError(f"SkillSampler.radius must be > 0, got {radius}")
        self.skill_dim = skill_dim
        self.radius = float(radius)
        self.device = torch.device(device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    def __call__(self, reset_mask: torch.Tensor, z: torch.Tensor) -> None:
        """Write new skills into ``z`` (float (N, d), in place) for the worlds where ``reset_mask`` (bool (N,)) is set."""
        if z.ndim != 2 or z.shape[1] != self.skill_dim:
            raise ValueError(f"skill buffer must have shape (N, {self.skill_dim}), got {tuple(z.shape)}")
        if reset_mask.shape != z.shape[:1]:
            raise ValueError(f"reset_mask must have shape ({z.shape[0]},), got {tuple(reset_mask.shape)}")
        fresh = sample_skills(z.shape[0], self.skill_dim, self.radius, self.generator, self.device).to(z.dtype)
        z.copy_(torch.where(reset_mask[:, None].to(torch.bool), fresh, z))

    def state_dict(self) -> dict:
        """The generator state, so a resumed run draws the same skills."""
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state: dict) -> None:
        self.generator.set_state(state["generator"])
