"""The methods' encoders: the latent encoder φ (Ours, LSD, METRA; ASE's on transitions), CASSI's discriminator
ensemble and DOMiNiC's feature map with its successor features.

Inputs are the raw ``state`` observation group, NOT normalised. The constraint every method puts on φ,
‖φ(s′) − φ(s)‖ ≤ d(s, s′) with d the Euclidean distance ‖s′ − s‖ (Ours, LSD), is stated in the units of
the raw state: it is what makes a latent step of a given length cost a real step of at least that
length (metres of base travel, radians of joint motion, ...). A running normaliser in front of φ would
rescale every state dimension by a moving statistic, so the constraint would bound the latent step by
a distance in whitened units that drift during training, and the skill radius (``SkillConfig.skill_radius``,
chosen against LSD's per-step latent travel in raw units over an episode) would lose its meaning.

Every encoder reads the columns :func:`encoder_columns` selects (``SkillConfig.encoder_input``): the
whole state, the base x, y (the paper's "XYO" variants) or the base linear velocity (the DOMiNiC variant
that locomotes). The selection happens inside the encoder, so its callers always pass whole states.
"""

from __future__ import annotations

import torch
from rsl_rl.modules import MLP
from torch import nn
from torch.nn.utils.parametrizations import spectral_norm

from csd.learn.mlp import mlp_forward

def encoder_columns(encoder_input: str, base_position: slice, base_velocity: slice | None) -> tuple[int, int] | None:
    """(start, stop) of the state columns an encoder reads, ``None`` for the whole state, from where the env's state
    holds the base position and linear velocity (``SkillEnv.base_position``, ``SkillEnv.base_velocity``)."""
    if encoder_input == "full":
        return None
    if encoder_input == "xy":
        return base_position.start, base_position.start + 2
    if encoder_input != "velocity":
        raise ValueError(f"SkillConfig.encoder_input: unknown {encoder_input!r} (SkillConfig checks its choices)")
    if base_velocity is None:
        raise ValueError("SkillConfig.encoder_input: 'velocity' reads the base velocity, which this env's state lacks")
    return base_velocity.start, base_velocity.stop


def live_fraction(mlp: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """The smallest fraction, over the hidden layers of ``mlp``, of units whose pre-activation is > 0 on at least
    one row of ``x``, a float scalar tensor. A ReLU unit that is ≤ 0 on every state passes no gradient, and once a
    whole layer is, φ is constant and stays so."""
    fractions = []
    for layer in mlp:
        if not isinstance(layer, nn.Linear):  # spectral_norm's parametrised layers subclass it
            fractions.append((x > 0).any(dim=0).float().mean())
        x = layer(x)
    return torch.stack(fractions).min()


class _Columns(nn.Module):
    """A module that reads the columns ``columns`` (start, stop) of a (B, S) state, or all of them (``None``)."""

    def __init__(self, state_dim: int, columns: tuple[int, int] | None) -> None:
        super().__init__()
        if state_dim <= 0:
            raise ValueError(f"{type(self).__name__}.state_dim must be > 0, got {state_dim}")
        if columns is not None and not 0 <= columns[0] < columns[1] <= state_dim:
            raise ValueError(f"{type(self).__name__}.columns {columns} lie outside the state's {state_dim} columns")
        self.columns = None if columns is None else (int(columns[0]), int(columns[1]))
        self.input_dim = state_dim if columns is None else columns[1] - columns[0]

    def select(self, state: torch.Tensor) -> torch.Tensor:
        """The columns this encoder reads of a (B, S) state."""
        return state if self.columns is None else state[:, self.columns[0]:self.columns[1]]

    def live_units(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """:func:`live_fraction` of this encoder's MLPs on a batch of transitions (the smallest over its MLPs), a
        float scalar tensor; 1 for an encoder without hidden units."""
        return state.new_ones(())


class SkillEncoder(_Columns):
    """φ: an MLP (``activation`` between the hidden layers, linear output) from the raw state to the latent.

    Args:
        state_dim: S, the width of the ``state`` observation group.
        skill_dim: d, the latent (= skill) dimension.
        hidden_dims: hidden layer sizes; the paper's (256, 128, 64) by default.
        columns: the state columns φ reads (:func:`encoder_columns`); ``None``: all.
        pair: φ reads a transition, φ(s, s′) of the concatenated pair (ASE's encoder of AMP observation
            pairs), instead of a state; then only :meth:`transition` applies.
        spectral: spectral normalisation of every linear layer (``torch.nn.utils.parametrizations``, one
            power iteration per forward), so that every layer, and with (leaky) ReLU φ, is 1-Lipschitz in L2:
            ‖φ(s′) − φ(s)‖ ≤ ‖s′ − s‖ holds by construction. This is LSD's own Lipschitz constraint
            (``spectral_normalization`` of the trajectory encoder in seohongpark/LSD, coefficient 1).
        activation: rsl-rl's name of the hidden activation (``SkillConfig.encoder_activation``).
    """

    def __init__(self, state_dim: int, skill_dim: int, hidden_dims: tuple[int, ...] = (256, 128, 64),
                 columns: tuple[int, int] | None = None, pair: bool = False, spectral: bool = False,
                 activation: str = "relu") -> None:
        super().__init__(state_dim, columns)
        if not hidden_dims:
            raise ValueError("SkillEncoder.hidden_dims must name at least one hidden layer")
        self.pair = pair
        self.mlp = MLP(self.input_dim * (2 if pair else 1), skill_dim, tuple(hidden_dims), activation=activation)
        if spectral:
            for i, layer in enumerate(self.mlp):
                if isinstance(layer, nn.Linear):
                    self.mlp[i] = spectral_norm(layer)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """φ(s): float (B, S) raw state → float (B, d) latent."""
        if self.pair:
            raise ValueError("this encoder reads transitions (s, s′), not states: use transition()")
        return self.mlp(self.select(state))

    def transition(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """Δφ = φ(s′) − φ(s) of a batch of transitions, float (B, d); one forward pass for both ends
        (with ``pair``: φ(s, s′)).

        The MLP runs through :func:`csd.learn.mlp.mlp_forward` (the values of ``self.mlp``, a faster
        backward) on every learning path, the two ends as two blocks, so that the output bias, which
        cancels in Δφ, gets a gradient of exactly 0 rather than rounding noise that Adam would turn into
        steps of about the learning rate.
        """
        s, s_next = self.select(state), self.select(next_state)
        if self.pair:
            return mlp_forward(self.mlp, torch.cat((s, s_next), dim=1))
        phi = mlp_forward(self.mlp, torch.cat((s, s_next), dim=0), blocks=2)
        return phi[s.shape[0]:] - phi[: s.shape[0]]

    def live_units(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        s, s_next = self.select(state), self.select(next_state)
        return live_fraction(self.mlp, torch.cat((s, s_next), dim=1 if self.pair else 0))


class Discriminators(_Columns):
    """An ensemble of discriminators q_m(z | s) over K discrete skills: M independent MLPs (``activation``) from the
    state to K logits. The members differ only by their initialisation and see the same batches, as in
    DISDAIN (Strouse et al. 2021), whose bonus is their disagreement.

    Args:
        state_dim: S.
        num_skills: K.
        members: M.
        hidden_dims: hidden layer sizes of each member.
        columns: the state columns they read (:func:`encoder_columns`).
        activation: rsl-rl's name of the hidden activation.
    """

    def __init__(self, state_dim: int, num_skills: int, members: int, hidden_dims: tuple[int, ...],
                 columns: tuple[int, int] | None = None, activation: str = "relu") -> None:
        super().__init__(state_dim, columns)
        if members < 1:
            raise ValueError(f"Discriminators.members must be >= 1, got {members}")
        self.members = nn.ModuleList(
            MLP(self.input_dim, num_skills, tuple(hidden_dims), activation=activation) for _ in range(members)
        )

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """Logits of every member, float (M, B, K), for raw states (B, S)."""
        x = self.select(state)
        return torch.stack([member(x) for member in self.members])

    def live_units(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        x = self.select(next_state)  # q(z | s′) reads the successor
        return torch.stack([live_fraction(member, x) for member in self.members]).min()


class SuccessorFeatures(_Columns):
    """DOMiNiC's feature map φ(s) (the selected state columns, raw: not normalised) and the successor
    features ψ_k = E_{s ~ d_k}[φ(s)] of the K skills, a moving average of the features each skill visits.

    ψ is an ``nn.Parameter`` that never gets a gradient (``requires_grad=False``): the moving average
    writes it, and as a parameter it travels with the encoder's state dict and the optimiser code needs no
    case for an encoder with nothing to train.

    Args:
        state_dim: S.
        num_skills: K.
        columns: the state columns that are the features (:func:`encoder_columns`).
    """

    def __init__(self, state_dim: int, num_skills: int, columns: tuple[int, int] | None = None) -> None:
        super().__init__(state_dim, columns)
        self.psi = nn.Parameter(torch.zeros(num_skills, self.input_dim), requires_grad=False)

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        """φ(s), float (B, F), for raw states (B, S)."""
        return self.select(state)
