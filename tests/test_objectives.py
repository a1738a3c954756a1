"""Objectives of Ours, LSD and METRA against hand-worked numbers and plain formulas; the Lagrange multiplier."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from csd.config import ObjectiveConfig
from csd.encoder import SkillEncoder
from csd.objectives import LagrangeMultiplier, make_objective

N = 10
EPS = 1e-6
# One transition worked by hand: N·Δφ = (1, 2), z = (2, 1), so N·Δφ − z = (−1, 1).
DPHI = torch.tensor([[0.1, 0.2]])
Z = torch.tensor([[2.0, 1.0]])
S = torch.zeros(1, 3)
S_FAR = torch.tensor([[0.3, 0.0, 0.4]])  # ‖s′ − s‖ = 0.5 ≥ ‖Δφ‖ = √0.05 ≈ 0.224: satisfied
S_NEAR = torch.tensor([[0.1, 0.0, 0.0]])  # ‖s′ − s‖ = 0.1 < 0.224: violated


def _objective(method: str, **kw):
    return make_objective(ObjectiveConfig(method=method, slack=EPS, **kw), N)


def test_ours_by_hand():
    ours = _objective("ours", sigma=0.5, smooth_l1_beta=5.0)
    assert ours.skill_error(DPHI, Z).item() == pytest.approx(2.0)
    assert ours.intrinsic_reward(DPHI, Z).item() == pytest.approx(1.0 / (1.0 + 0.5 * 2.0))
    # |error| = 1 < β = 5: 0.5·1²/5 per dimension, summed over the two.
    assert ours.objective_loss(DPHI, Z).item() == pytest.approx(0.2)
    assert ours.constraint(DPHI, S, S_FAR).item() == pytest.approx(EPS)
    assert ours.constraint(DPHI, S, S_NEAR).item() == pytest.approx(0.01 - 0.05)
    terms = ours.encoder_loss(DPHI, Z, S, S_NEAR, torch.tensor(30.0))
    assert terms.objective.item() == pytest.approx(0.2)
    assert terms.total.item() == pytest.approx(0.2 - 30.0 * (0.01 - 0.05))


def test_ours_smooth_l1_beyond_beta_is_linear():
    ours = _objective("ours", smooth_l1_beta=5.0)
    # N·Δφ − z = (10 − 2, 0 − 1) = (8, −1): 8 − β/2 and 0.5·1/β.
    assert ours.objective_loss(torch.tensor([[1.0, 0.0]]), Z).item() == pytest.approx(8 - 2.5 + 0.1)


def test_lsd_and_metra_by_hand():
    lsd, metra = _objective("lsd"), _objective("metra")
    for m in (lsd, metra):
        assert m.intrinsic_reward(DPHI, Z).item() == pytest.approx(0.4)
        assert m.objective_loss(DPHI, Z).item() == pytest.approx(-0.4)
    assert lsd.constraint(DPHI, S, S_NEAR).item() == pytest.approx(-0.04)
    # METRA's temporal distance ignores the states: one step may move φ by up to 1.
    assert metra.constraint(DPHI, S, S_NEAR).item() == pytest.approx(EPS)
    big = torch.tensor([[1.0, 1.0]])
    assert metra.constraint(big, S, S_FAR).item() == pytest.approx(1.0 - 2.0)
    terms = lsd.encoder_loss(DPHI, Z, S, S_NEAR, torch.tensor(2.0))
    assert terms.total.item() == pytest.approx(-0.4 - 2.0 * -0.04)


def test_mean_norm_is_the_public_codes_per_dimension_mean():
    lsd = _objective("lsd", norm="mean")
    # mean(Δs²) = 0.01/3, mean(Δφ²) = 0.05/2.
    assert lsd.constraint(DPHI, S, S_NEAR).item() == pytest.approx(0.01 / 3 - 0.05 / 2)


def _smooth_l1(x: np.ndarray, beta: float) -> np.ndarray:
    a = np.abs(x)
    return np.where(a < beta, 0.5 * x**2 / beta, a - 0.5 * beta)


@pytest.mark.parametrize("method", ["ours", "lsd", "metra"])
def test_against_numpy_on_random_batches(method):
    rng = np.random.default_rng(0)
    B, d, S_dim = 257, 3, 7
    dphi, z = rng.normal(size=(B, d)) * 2, rng.normal(size=(B, d)) * 20
    s, s2 = rng.normal(size=(B, S_dim)), rng.normal(size=(B, S_dim))
    sigma, beta, lam = 3e-3, 5.0, 12.5
    m = make_objective(ObjectiveConfig(method=method, sigma=sigma, smooth_l1_beta=beta, slack=EPS), N)
    t = lambda x: torch.tensor(x, dtype=torch.float32)
    e = ((N * dphi - z) ** 2).sum(1)
    if method == "ours":
        loss, reward, dist_sq = _smooth_l1(N * dphi - z, beta).sum(1), 1 / (1 + sigma * e), ((s2 - s) ** 2).sum(1)
    else:
        inner = (dphi * z).sum(1)
        loss, reward = -inner, inner
        dist_sq = ((s2 - s) ** 2).sum(1) if method == "lsd" else np.ones(B)
    c = np.minimum(EPS, dist_sq - (dphi**2).sum(1))
    np.testing.assert_allclose(m.objective_loss(t(dphi), t(z)).numpy(), loss, rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(m.intrinsic_reward(t(dphi), t(z)).numpy(), reward, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(m.skill_error(t(dphi), t(z)).numpy(), e, rtol=1e-5)
    np.testing.assert_allclose(m.constraint(t(dphi), t(s), t(s2)).numpy(), c, rtol=1e-5, atol=1e-5)
    total = m.encoder_loss(t(dphi), t(z), t(s), t(s2), torch.tensor(lam)).total.item()
    assert total == pytest.approx(loss.mean() - lam * c.mean(), rel=1e-4)


def test_encoder_sees_lambda_detached_and_the_penalty_shrinks_violating_steps():
    torch.manual_seed(0)
    enc = SkillEncoder(3, 2, (16, 16))
    lsd = _objective("lsd")
    lam = LagrangeMultiplier(30.0, 1e-4)
    s, s2 = torch.zeros(64, 3), torch.randn(64, 3) * 1e-3
    z = torch.randn(64, 2)
    with torch.no_grad():
        for p in enc.parameters():
            p.mul_(20.0)  # make φ steep, so every tiny step violates ‖Δφ‖ ≤ ‖Δs‖
    dphi = enc.transition(s, s2)
    terms = lsd.encoder_loss(dphi, z, s, s2, lam.value)
    assert (terms.constraint < 0).all()
    terms.total.backward()
    assert lam.log_lambda.grad is None
    before = dphi.norm(dim=1).mean().item()
    opt = torch.optim.SGD(enc.parameters(), lr=1e-6)
    opt.step()
    assert enc.transition(s, s2).norm(dim=1).mean().item() < before


def test_lambda_rises_while_violated_and_decays_when_it_holds():
    rising = LagrangeMultiplier(30.0, 1e-2)
    values = [rising.value.item()]
    for _ in range(20):
        rising.step(torch.tensor(-0.5))
        values.append(rising.value.item())
    assert all(b > a for a, b in zip(values, values[1:]))
    # Adam normalises the step: about lr in log λ per step, whatever the size of the violation.
    assert np.log(values[-1] / values[0]) == pytest.approx(20 * 1e-2, rel=0.05)
    holding = LagrangeMultiplier(30.0, 1e-2)
    values = [holding.value.item()]
    for _ in range(20):
        holding.step(torch.tensor(EPS))
        values.append(holding.value.item())
    assert all(b < a for a, b in zip(values, values[1:]))
    assert np.log(values[0] / values[-1]) == pytest.approx(20 * 1e-2, rel=0.05)


def test_lambda_starts_at_init_and_rejects_non_positive():
    assert LagrangeMultiplier(30.0, 1e-4).value.item() == pytest.approx(30.0)
    with pytest.raises(ValueError, match="> 0"):
        LagrangeMultiplier(0.0, 1e-4)


def test_unknown_method_is_refused_by_name():
    with pytest.raises(ValueError, match="method"):
        ObjectiveConfig(method="diayn")
    forged = ObjectiveConfig()
    object.__setattr__(forged, "method", "diayn")
    with pytest.raises(ValueError, match="diayn"):
        make_objective(forged, N)


def test_bad_config_fields_are_named():
    with pytest.raises(ValueError, match="norm"):
        ObjectiveConfig(norm="l1")
    with pytest.raises(ValueError, match="episode_length"):
        make_objective(ObjectiveConfig(), 0)
    assert dataclasses.replace(ObjectiveConfig(), norm="mean").norm == "mean"
