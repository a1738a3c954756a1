"""The latent encoder φ: state → latent of the skill's dimension.

Inputs are the raw ``state`` observation group, NOT normalised. The constraint every method puts on φ,
‖φ(s′) − φ(s)‖ ≤ d(s, s′) with d the Euclidean distance ‖s′ − s‖ (Ours, LSD), is stated in the units of
the raw state: it is what makes a latent step of a given length cost a real step of at least that
length (metres of base travel, radians of joint motion, ...). A running normaliser in front of φ would
rescale every state dimension by a moving statistic, so the constraint would bound the latent step by
a distance in whitened units that drift during training, and the skill radius (50, chosen against
LSD's per-step latent travel of ~0.17 in raw units over 300 steps) would lose its meaning.
"""

from __future__ import annotations

import torch
from rsl_rl.modules import MLP
from torch import nn

from csd.fast_update import mlp_forward


class SkillEncoder(nn.Module):
    """φ: an MLP (ReLU between the hidden layers, linear output) from the raw state to the latent.

    Args:
        state_dim: S, the width of the ``state`` observation group.
        skill_dim: d, the latent (= skill) dimension.
        hidden_dims: hidden layer sizes; the paper's (256, 128, 64) by default.
    """

    def __init__(self, state_dim: int, skill_dim: int, hidden_dims: tuple[int, ...] = (256, 128, 64)) -> None:
        super().__init__()
        if state_dim <= 0:
            raise ValueError(f"SkillEncoder.state_dim must be > 0, got {state_dim}")
        if not hidden_dims:
            raise ValueError("SkillEncoder.hidden_dims must name at least one hidden layer")
        self.state_dim = state_dim
        self.skill_dim = skill_dim
        self.mlp = MLP(state_dim, skill_dim, tuple(hidden_dims), activation="relu")

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """φ(s): float (B, S) raw state → float (B, d) latent."""
        return self.mlp(state)

    def transition(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """Δφ = φ(s′) − φ(s) of a batch of transitions, float (B, d); one forward pass for both ends.

        The MLP runs through :func:`csd.fast_update.mlp_forward` (the values of ``self.mlp``, a faster
        backward) on every learning path, the two ends as two blocks, so that the output bias, which
        cancels in Δφ, gets a gradient of exactly 0 rather than rounding noise that Adam would turn into
        steps of about the learning rate.
        """
        phi = mlp_forward(self.mlp, torch.cat((state, next_state), dim=0), blocks=2)
        return phi[state.shape[0]:] - phi[: state.shape[0]]
