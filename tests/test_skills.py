"""Skill priors: uniform by area (disc) and by volume (ball), the unit sphere, the normal and one-hot skills;
their checks, and the env hook."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from csd.env.skills import SkillPrior, SkillSampler

R = 50.0
COUNT = 200_000
# Kolmogorov–Smirnov bound: the 1e-3 critical value for n = 2e5 is 1.95/√n ≈ 0.0044. A sampler that
# draws r = R·u has sup |u − u²| = 0.25 against the disc CDF, far outside it.
KS_BOUND = 0.006


def _ks(samples: np.ndarray, cdf) -> float:
    x = np.sort(samples)
    n = len(x)
    f = cdf(x)
    return float(max(np.max(np.arange(1, n + 1) / n - f), np.max(f - np.arange(n) / n)))


def _draw(skill_dim: int, seed: int = 0, distribution: str = "disc", count: int = COUNT) -> np.ndarray:
    g = torch.Generator().manual_seed(seed)
    return SkillPrior(distribution, skill_dim, R).sample(count, g, "cpu").numpy().astype(np.float64)


@pytest.mark.parametrize("skill_dim", [2, 3])
def test_radius_cdf_is_uniform_by_area_or_volume(skill_dim):
    z = _draw(skill_dim)
    r = np.linalg.norm(z, axis=1)
    assert r.max() <= R * (1 + 1e-6)
    assert _ks(r, lambda x: (x / R) ** skill_dim) < KS_BOUND


def test_ks_margin_rejects_a_radius_uniform_sampler():
    u = np.random.default_rng(0).random(COUNT)
    assert _ks(R * u, lambda x: (x / R) ** 2) > 10 * KS_BOUND


def test_disc_angle_is_uniform():
    z = _draw(2, seed=1)
    angle = np.arctan2(z[:, 1], z[:, 0])
    assert _ks(angle, lambda x: (x + math.pi) / (2 * math.pi)) < KS_BOUND


def test_ball_direction_is_uniform_on_the_sphere():
    z = _draw(3, seed=2)
    unit = z / np.linalg.norm(z, axis=1, keepdims=True)
    # Uniform on S²: the cosine of the polar angle is U(-1, 1) (Archimedes) and the azimuth is U(-π, π).
    assert _ks(unit[:, 2], lambda x: (x + 1) / 2) < KS_BOUND
    azimuth = np.arctan2(unit[:, 1], unit[:, 0])
    assert _ks(azimuth, lambda x: (x + math.pi) / (2 * math.pi)) < KS_BOUND


def test_sampler_writes_only_masked_worlds_in_place_and_is_seeded():
    z = torch.full((6, 2), 7.0)
    buffer = z.data_ptr()
    mask = torch.tensor([True, False, True, False, False, True])
    SkillSampler(2, R, seed=3, device="cpu")(mask, z)
    assert z.data_ptr() == buffer
    assert torch.all(z[~mask] == 7.0)
    assert torch.all(torch.linalg.norm(z[mask], dim=1) <= R)
    assert not torch.any(z[mask] == 7.0)
    again = torch.full((6, 2), 7.0)
    SkillSampler(2, R, seed=3, device="cpu")(mask, again)
    assert torch.equal(z, again)
    other = torch.full((6, 2), 7.0)
    SkillSampler(2, R, seed=4, device="cpu")(mask, other)
    assert not torch.equal(z, other)


def test_sampler_state_round_trip_repeats_the_stream():
    a = SkillSampler(3, R, seed=0, device="cpu")
    state = a.state_dict()
    first = torch.zeros(5, 3)
    a(torch.ones(5, dtype=torch.bool), first)
    b = SkillSampler(3, R, seed=99, device="cpu")
    b.load_state_dict(state)
    second = torch.zeros(5, 3)
    b(torch.ones(5, dtype=torch.bool), second)
    assert torch.equal(first, second)


@pytest.mark.parametrize("skill_dim", [1, 4])
def test_skill_dim_outside_2_3_is_refused(skill_dim):
    with pytest.raises(ValueError, match="skill_dim"):
        SkillSampler(skill_dim, R, seed=0, device="cpu")
    with pytest.raises(ValueError, match="skill_dim"):
        SkillPrior("sphere", skill_dim, 1.0)


@pytest.mark.parametrize("prior, field", [
    (("categorical", 1, 1.0), "width"), (("disc", 2, 0.0), "radius"), (("normal", 3, -1.0), "radius"),
    (("beta", 2, 1.0), "distribution"),
])
def test_a_bad_prior_is_refused_by_its_field(prior, field):
    with pytest.raises(ValueError, match=f"SkillPrior.{field}"):
        SkillPrior(*prior)
    distribution, width, radius = prior
    with pytest.raises(ValueError, match=f"SkillPrior.{field}"):
        SkillSampler(width, radius, seed=0, device="cpu", distribution=distribution)


def test_wrong_buffer_shape_is_refused():
    with pytest.raises(ValueError, match="shape"):
        SkillSampler(2, R, seed=0, device="cpu")(torch.ones(4, dtype=torch.bool), torch.zeros(4, 3))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.gpu
def test_sampler_runs_on_cuda():
    z = torch.zeros(8, 2, device="cuda")
    SkillSampler(2, R, seed=0, device="cuda")(torch.ones(8, dtype=torch.bool, device="cuda"), z)
    assert torch.all(torch.linalg.norm(z, dim=1) <= R)


def test_native_metra_skills_are_unit_vectors_uniform_in_angle():
    z = _draw(2, seed=5, distribution="sphere")
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 1.0, rtol=1e-6)
    angle = np.arctan2(z[:, 1], z[:, 0])
    assert _ks(angle, lambda x: (x + math.pi) / (2 * math.pi)) < KS_BOUND


def test_native_lsd_skills_are_standard_normal():
    z = _draw(3, seed=6, distribution="normal")
    normal_cdf = np.vectorize(lambda x: 0.5 * (1 + math.erf(x / math.sqrt(2))))
    for column in z.T:
        assert _ks(column, normal_cdf) < KS_BOUND
    # ... and not the disc, whose coordinates never leave [-R, R] and are not normal.
    disc = _draw(3)[:, 0] / R
    assert _ks(disc, normal_cdf) > 10 * KS_BOUND


def test_categorical_skills_are_one_hot_and_uniform():
    z = _draw(6, seed=7, distribution="categorical", count=60_000)
    assert np.array_equal(z.sum(1), np.ones(60_000)) and set(np.unique(z).tolist()) == {0.0, 1.0}
    frequency = z.mean(0)
    # Binomial std of a frequency is √(p(1 − p)/n) ≈ 0.0015; 5 std either side.
    np.testing.assert_allclose(frequency, 1 / 6, atol=0.008)


def test_sampler_of_a_prior_draws_that_prior():
    prior = SkillPrior("categorical", 5, 1.0)
    z = torch.zeros(32, 5)
    SkillSampler.of(prior, seed=0, device="cpu")(torch.ones(32, dtype=torch.bool), z)
    assert torch.equal(z, prior.sample(32, torch.Generator().manual_seed(0), "cpu"))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.gpu
def test_cuda_sampler_resumes_from_a_state_loaded_onto_the_gpu():
    """torch.load(..., map_location="cuda") puts the generator state on the GPU, as a resumed run's is."""
    a = SkillSampler(2, R, seed=0, device="cuda")
    state = {"generator": a.state_dict()["generator"].to("cuda")}
    first = torch.zeros(5, 2, device="cuda")
    a(torch.ones(5, dtype=torch.bool, device="cuda"), first)
    b = SkillSampler(2, R, seed=99, device="cuda")
    b.load_state_dict(state)
    second = torch.zeros(5, 2, device="cuda")
    b(torch.ones(5, dtype=torch.bool, device="cuda"), second)
    assert torch.equal(first, second)
