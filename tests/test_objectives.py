"""Objectives of every method against hand-worked numbers and plain formulas; the Lagrange multiplier and
spectral normalisation; skill priors and encoder inputs."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from csd.config import ObjectiveConfig, SkillConfig
from csd.env.skills import NORMAL_RADIUS
from csd.learn.encoder import SkillEncoder, encoder_columns
from csd.learn.objectives import LagrangeMultiplier, make_objective, skill_prior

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


# ------------------------------------------------------------------------------------------------
# ASE, CASSI, DOMiNiC and the Lipschitz options


def _rng_tensors(seed: int, *shapes):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=shape) for shape in shapes]


def _t(x) -> torch.Tensor:
    return torch.tensor(x, dtype=torch.float32)


def _skill(**kw) -> SkillConfig:
    return SkillConfig(encoder_hidden=(16, 8), **kw)


def test_ase_reward_and_loss_are_the_vmf_log_likelihood_of_the_unit_mean():
    torch.manual_seed(0)
    ase = _objective("ase")
    s, s2, raw_z = _rng_tensors(1, (64, 5), (64, 5), (64, 3))
    z = raw_z / np.linalg.norm(raw_z, axis=1, keepdims=True)
    encoder = ase.build_encoder(5, 3, _skill(), None)
    mu = ase.embed(encoder, _t(s), _t(s2))
    # μ = unit(MLP(s ⊕ s′)): the encoder reads the pair, not the two states apart.
    with torch.no_grad():
        raw = encoder.mlp(torch.cat((_t(s), _t(s2)), dim=1)).numpy()
    ref_mu = raw / np.linalg.norm(raw, axis=1, keepdims=True)
    np.testing.assert_allclose(mu.detach().numpy(), ref_mu, rtol=1e-5, atol=1e-6)
    # The vMF density on S² is κ/(4π sinh κ)·exp(κ μᵀz): log q is κ·μᵀz up to a constant in z.
    kappa = 2.5
    log_q = np.log(kappa / (4 * np.pi * np.sinh(kappa))) + kappa * (ref_mu * z).sum(1)
    loss = ase.objective_loss(mu, _t(z)).detach().numpy()
    assert np.ptp(log_q + kappa * loss) < 1e-5  # −κ·ℓ is log q up to the normaliser
    np.testing.assert_allclose(ase.intrinsic_reward(mu, _t(z)).detach().numpy(),
                               np.maximum((ref_mu * z).sum(1), 0.0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ase.skill_error(mu, _t(z)).detach().numpy(), 1 - (ref_mu * z).sum(1), rtol=1e-5, atol=1e-6)
    # No latent-distance constraint: the loss is the objective alone, whatever λ.
    terms = ase.encoder_loss(mu, _t(z), _t(s), _t(s2), torch.tensor(1e3))
    assert terms.total.item() == pytest.approx(loss.mean(), rel=1e-5)
    assert torch.equal(terms.constraint, torch.zeros(64))


def _entropy(p: np.ndarray) -> np.ndarray:
    return -(p * np.log(p)).sum(-1)


def _softmax(x: np.ndarray) -> np.ndarray:
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def test_cassi_discriminator_loss_reward_and_disdain_disagreement_against_numpy():
    M, B, K, w = 5, 40, 6, 0.7
    (logits,) = _rng_tensors(2, (M, B, K))
    logits *= 3
    k = np.random.default_rng(3).integers(K, size=B)
    z = np.eye(K)[k]
    cassi = _objective("cassi", disdain_weight=w)
    p = _softmax(logits)
    log_q = np.log(p[:, np.arange(B), k])  # (M, B)
    disagreement = _entropy(p.mean(0)) - _entropy(p).mean(0)
    np.testing.assert_allclose(cassi.disagreement(_t(logits)).numpy(), disagreement, rtol=1e-4, atol=1e-5)
    assert (disagreement >= -1e-7).all()
    np.testing.assert_allclose(cassi.intrinsic_reward(_t(logits), _t(z)).numpy(),
                               log_q.mean(0) + np.log(K) + w * disagreement, rtol=1e-4, atol=1e-5)
    ce = torch.stack([F.cross_entropy(_t(logits[m]), torch.tensor(k), reduction="none") for m in range(M)]).mean(0)
    torch.testing.assert_close(cassi.objective_loss(_t(logits), _t(z)), ce, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(cassi.skill_error(_t(logits), _t(z)).numpy(), (p.mean(0).argmax(-1) != k).astype(np.float32))
    # Members that agree have no disagreement; one confident member among uniform ones has some.
    assert cassi.disagreement(_t(np.repeat(logits[:1], M, 0))).abs().max().item() < 1e-5


def test_cassi_ensemble_members_differ_and_read_the_next_state():
    torch.manual_seed(0)
    cassi = _objective("cassi", ensemble_size=3)
    encoder = cassi.build_encoder(4, 6, _skill(), (1, 3))
    s, s2 = torch.randn(10, 4), torch.randn(10, 4)
    y = cassi.embed(encoder, s, s2)
    assert y.shape == (3, 10, 6)
    assert not torch.allclose(y[0], y[1])
    torch.testing.assert_close(y[2], encoder.members[2](s2[:, 1:3]))


def _nearest_reference(psi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    K = len(psi)
    away = np.zeros_like(psi)
    for i in range(K):
        d = [np.linalg.norm(psi[i] - psi[j]) if j != i else np.inf for j in range(K)]
        away[i] = psi[i] - psi[int(np.argmin(d))]
    return away, np.linalg.norm(away, axis=1)


@pytest.mark.parametrize("l0", [0.0, 2.0])
def test_dominic_distance_reward_against_numpy(l0):
    K, B, Fd = 5, 30, 3
    psi, phi = _rng_tensors(4, (K, Fd), (B, Fd))
    k = np.random.default_rng(5).integers(K, size=B)
    z = np.eye(K)[k]
    dominic = _objective("dominic", diversity_l0=l0)
    encoder = dominic.build_encoder(Fd, K, _skill(), None)
    with torch.no_grad():
        encoder.psi.copy_(_t(psi))
    away, length = _nearest_reference(psi)
    factor = 1 - (length / l0) ** 3 if l0 > 0 else np.ones(K)
    reward = (phi * away[k]).sum(1) * factor[k]
    np.testing.assert_allclose(dominic.intrinsic_reward(_t(phi), _t(z)).numpy(), reward, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(dominic.objective_loss(_t(phi), _t(z)).numpy(), -0.5 * length[k] ** 2, rtol=1e-5)
    nearest = np.array([np.argmin(np.linalg.norm(psi - f, axis=1)) for f in phi])
    np.testing.assert_array_equal(dominic.skill_error(_t(phi), _t(z)).numpy(), (nearest != k).astype(np.float32))
    # The reward is the policy gradient of ½‖ψ_k − ψ_j‖²: d/dψ_k along φ.
    assert dominic.encoder_loss(_t(phi), _t(z), _t(phi), _t(phi), torch.tensor(1.0)).total.requires_grad is False


def test_dominic_successor_feature_update_against_numpy():
    K, B, Fd, rate = 4, 50, 2, 0.3
    psi, phi = _rng_tensors(6, (K, Fd), (B, Fd))
    k = np.random.default_rng(7).integers(K - 1, size=B)  # the last skill is absent from the batch
    dominic = _objective("dominic", successor_feature_rate=rate)
    encoder = dominic.build_encoder(Fd, K, _skill(), None)
    with torch.no_grad():
        encoder.psi.copy_(_t(psi))
    dominic.after_step(encoder, _t(phi), _t(np.eye(K)[k]), lambda x: x)
    expected = psi.copy()
    for i in range(K - 1):
        expected[i] = psi[i] + rate * (phi[k == i].mean(0) - psi[i])
    np.testing.assert_allclose(encoder.psi.numpy(), expected, rtol=1e-5, atol=1e-6)
    # A reduction over ranks sums the batch statistics first: two identical ranks give the same means.
    with torch.no_grad():
        encoder.psi.copy_(_t(psi))
    dominic.after_step(encoder, _t(phi), _t(np.eye(K)[k]), lambda x: 2 * x)
    np.testing.assert_allclose(encoder.psi.numpy(), expected, rtol=1e-5, atol=1e-6)


def test_the_features_are_the_selected_raw_columns():
    dominic = _objective("dominic")
    encoder = dominic.build_encoder(6, 3, _skill(), (3, 5))
    s = torch.randn(7, 6)
    torch.testing.assert_close(dominic.embed(encoder, torch.zeros(7, 6), s), s[:, 3:5])


def test_spectral_normalisation_keeps_phi_1_lipschitz_and_drops_the_dual():
    torch.manual_seed(0)
    lsd = _objective("lsd", lipschitz="spectral")
    assert not lsd.constrained
    encoder = lsd.build_encoder(6, 2, _skill(), None)
    with torch.no_grad():
        for p in encoder.parameters():
            p.mul_(30.0)  # steep weights: without the normalisation φ would stretch every step
        for _ in range(50):  # the power iterations of training-mode forwards settle σ
            encoder(torch.randn(4, 6))
    s, s2 = torch.randn(256, 6), torch.randn(256, 6)
    dphi = lsd.embed(encoder, s, s2).detach()
    assert (dphi.norm(dim=1) <= (s2 - s).norm(dim=1) * (1 + 1e-3)).all()
    plain = _objective("lsd").build_encoder(6, 2, _skill(), None)
    with torch.no_grad():
        for p in plain.parameters():
            p.mul_(30.0)
    assert ((plain.transition(s, s2).norm(dim=1) > (s2 - s).norm(dim=1))).any()
    terms = lsd.encoder_loss(dphi, torch.randn(256, 2), s, s2, torch.tensor(30.0))
    assert terms.total.item() == pytest.approx(terms.objective.item())
    assert (terms.constraint >= -1e-3).all()


def test_spectral_normalisation_is_refused_where_the_distance_is_not_euclidean():
    for method in ("metra", "ase", "cassi", "dominic"):
        with pytest.raises(ValueError, match="lipschitz"):
            ObjectiveConfig(method=method, lipschitz="spectral")


@pytest.mark.parametrize("method, prior, distribution, width, radius", [
    ("ours", "paper", "disc", 2, 50.0), ("ours", "native", "disc", 2, 50.0), ("lsd", "paper", "disc", 2, 50.0),
    ("lsd", "native", "normal", 2, NORMAL_RADIUS[2]), ("metra", "native", "sphere", 2, 1.0),
    ("ase", "paper", "sphere", 2, 1.0), ("cassi", "paper", "categorical", 6, 1.0),
    ("dominic", "native", "categorical", 6, 1.0),
])
def test_each_method_draws_from_its_prior(method, prior, distribution, width, radius):
    p = skill_prior(SkillConfig(skill_prior=prior), method)
    assert (p.distribution, p.width, p.radius) == (distribution, width, pytest.approx(radius))


def test_encoder_inputs_select_the_columns_the_env_contract_declares():
    from csd.env.anymal import AnymalEnv
    from csd.env.pointmass import PointMassEnv, PointMassSettings
    from kernels.observations import STATE_FIELDS, slices

    named = slices(STATE_FIELDS)  # what the ANYmal's state kernel packs where
    assert (AnymalEnv.base_position, AnymalEnv.base_heading, AnymalEnv.base_velocity) == (
        named["base_pos"], named["base_quat"], named["base_lin_vel"])
    for env in (AnymalEnv, PointMassEnv(2, settings=PointMassSettings(dim=3, state_velocity=True))):
        position, velocity = env.base_position, env.base_velocity
        assert encoder_columns("full", position, velocity) is None
        assert encoder_columns("xy", position, velocity) == (position.start, position.start + 2)
        assert encoder_columns("velocity", position, velocity) == (velocity.start, velocity.stop)
    bare = PointMassEnv(2)
    assert bare.base_velocity is None
    with pytest.raises(ValueError, match="encoder_input: 'velocity' reads the base velocity"):
        encoder_columns("velocity", bare.base_position, bare.base_velocity)
    encoder = SkillEncoder(7, 2, (8,), columns=(3, 5))
    s = torch.randn(4, 7)
    torch.testing.assert_close(encoder(s), encoder.mlp(s[:, 3:5]))


def _disc(count: int, radius: float, gen: torch.Generator) -> torch.Tensor:
    r = radius * torch.rand(count, generator=gen).sqrt()
    a = 2 * np.pi * torch.rand(count, generator=gen)
    return torch.stack((r * a.cos(), r * a.sin()), dim=1)


def test_live_units_are_the_smallest_layers_fraction_of_units_positive_somewhere_against_numpy():
    torch.manual_seed(1)
    encoder = SkillEncoder(6, 2, (16, 8))
    s, s_next = torch.randn(40, 6), torch.randn(40, 6)
    x = torch.cat((s, s_next)).numpy()
    fractions = []
    for layer in encoder.mlp:
        if isinstance(layer, torch.nn.Linear):
            x = x @ layer.weight.detach().numpy().T + layer.bias.detach().numpy()
        else:
            fractions.append((x > 0).any(axis=0).mean())
            x = np.maximum(x, 0)
    assert encoder.live_units(s, s_next).item() == pytest.approx(min(fractions))
    with torch.no_grad():
        encoder.mlp[2].bias[:5] = -1e6  # five of the second layer's eight units never fire
    assert encoder.live_units(s, s_next).item() == pytest.approx(3 / 8)


@pytest.mark.slow
@pytest.mark.parametrize("activation, recovers", [("relu", False), ("lrelu", True)])
def test_a_relu_phi_left_constant_by_motion_without_z_never_learns_again_a_leaky_one_does(activation, recovers):
    """Ours' encoder update on robot-scale transitions: while the motion carries nothing of z, its best answer is
    Δφ = 0, which a ReLU φ reaches by switching its units off for good; once the base drifts along z, only the
    leaky φ learns it."""
    from csd.learn.encoder_update import EncoderUpdate

    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    cfg = ObjectiveConfig(method="ours")
    objective = make_objective(cfg, 300)
    encoder = objective.build_encoder(37, 2, SkillConfig(encoder_activation=activation), None)  # the paper's sizes
    update = EncoderUpdate(objective, cfg, encoder, LagrangeMultiplier(cfg.lambda_init, cfg.lambda_lr), 37, "cpu")
    # Per-step changes of base position, velocities, quaternion, joint positions and velocities.
    scale = torch.tensor([0.3] * 3 + [0.5] * 3 + [1.0] * 3 + [0.2] * 4 + [0.3] * 12 + [5.0] * 12)
    step = torch.tensor([0.01] * 3 + [0.1] * 3 + [0.5] * 3 + [0.01] * 4 + [0.05] * 12 + [2.0] * 12)

    def update_on(drift: float) -> dict:
        s = torch.randn(1536, 37, generator=gen) * scale
        s_next = s + torch.randn(1536, 37, generator=gen) * step
        z = _disc(1536, 50.0, gen)
        s_next[:, :2] += drift * z / 300  # the base travels drift·z over an episode
        return update.run(s, s_next, z) | {"live": encoder.live_units(s, s_next).item()}

    for _ in range(60):
        logs = update_on(0.0)
    assert (logs["live"] > 0) == recovers
    for _ in range(60):
        logs = update_on(0.15)
    if recovers:  # typically 0.43
        assert logs["skill_error_ratio"] < 0.6, logs
    else:
        assert logs["live"] == 0 and logs["skill_error_ratio"] == pytest.approx(1.0), logs


def test_the_skill_error_ratio_of_a_constant_phi_is_1_whatever_skills_the_transitions_hold():
    """Where large skills fall early, the transitions hold mostly small ones: a constant φ's skill error is their
    mean ‖z‖², below R²/2, and only the ratio tells that φ explains nothing."""
    from csd.learn.encoder_update import EncoderUpdate

    gen = torch.Generator().manual_seed(2)
    cfg = ObjectiveConfig(method="ours")
    objective = make_objective(cfg, N)
    encoder = objective.build_encoder(6, 2, _skill(encoder_activation="relu"), None)
    with torch.no_grad():
        encoder.mlp[0].bias.fill_(-1e6)  # a dead ReLU layer: φ constant, and no gradient to move it
    update = EncoderUpdate(objective, cfg, encoder, LagrangeMultiplier(cfg.lambda_init, cfg.lambda_lr), 6, "cpu")
    z = _disc(256, 20.0, gen)  # the survivors of a disc of radius 50
    logs = update.run(torch.randn(256, 6, generator=gen), torch.randn(256, 6, generator=gen), z)
    assert logs["skill_error"] == pytest.approx(z.square().sum(1).mean().item(), rel=1e-5)
    assert logs["skill_error"] < 50.0**2 / 2 and logs["skill_error_ratio"] == pytest.approx(1.0, rel=1e-6)
