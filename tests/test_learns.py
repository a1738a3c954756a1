"""It learns: on the point mass, each method family does what the paper says of it.

* Ours: travel grows with ‖z‖ and φ matches z. LSD and METRA: travel near the maximum whatever ‖z‖.
* ASE and CASSI on XY inputs: the skills are told apart (far above chance), but they travel far less than LSD.
* DOMiNiC on velocity inputs: each skill its own velocity.

The paper's scales are kept: skills in the disc of radius 50 (ours, lsd, metra), LSD's raw reward Δφᵀz, a
small action penalty as the only extrinsic term. Only PPO's size and epochs are cut down for a CPU minute
(and the comparison methods' encoders, which need no more). Distances are measured on a fresh env with
chosen skills: for the disc |z| ∈ [10, 20] ("small") against |z| ∈ [40, 50] ("large"). With a perfectly
matched φ = position, Ours travels |z| (ratio 3) and LSD travels max_speed·dt·N = 75 for every skill (ratio 1).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from pathlib import Path

import pytest
import torch

from csd import config as C
from csd.env.pointmass import PointMassEnv, PointMassSettings
from csd.learn.objectives import skill_prior
from train.runner import SkillRunner, train
from train.skill_runner import build_run

EPISODE = 50
ITERATIONS = 80
RADIUS = 50.0
ENVS = 128
SMALL = (10.0, 20.0)
LARGE = (40.0, 50.0)


def _cfg(method: str, run_dir: Path, encoder_input: str = "full", iterations: int = ITERATIONS,
         encoder_hidden: tuple[int, ...] = (256, 128, 64), **objective) -> C.TrainConfig:
    return C.TrainConfig(
        iterations=iterations,
        device="cpu",
        run_dir=str(run_dir),
        save_interval=iterations,
        seed=0,
        skill=C.SkillConfig(skill_radius=RADIUS, encoder_input=encoder_input, encoder_hidden=encoder_hidden),
        objective=C.ObjectiveConfig(method=method, encoder_epochs=5, **objective),
        ppo=C.PPOConfig(actor_hidden=(64, 64), critic_hidden=(64, 64), num_steps_per_env=EPISODE,
                        num_learning_epochs=5, entropy_coef=0.0, init_noise_std=0.5),
        env=C.EnvConfig(num_envs=ENVS, episode_length=EPISODE),
    )


def _env(cfg: C.TrainConfig, num_envs: int) -> PointMassEnv:
    width = skill_prior(cfg.skill, cfg.objective.method).width
    settings = PointMassSettings(state_velocity=cfg.skill.encoder_input == "velocity")
    return PointMassEnv(num_envs, episode_length=EPISODE, skill_dim=width, settings=settings)


@contextlib.contextmanager
def _one_torch_thread():
    """torch's ops on one thread for the block. The networks are small, so a second thread gains little, and
    on a busy CPU each op waits for it to be scheduled: with another process running, the training took
    many times longer on two threads than on one."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """``trained(method, encoder_input, **settings)`` → the config of a run trained once per module."""
    runs: dict[tuple, C.TrainConfig] = {}

    def get(method: str, encoder_input: str = "full", **settings) -> C.TrainConfig:
        key = (method, encoder_input)
        if key not in runs:
            cfg = _cfg(method, tmp_path_factory.mktemp(method), encoder_input, **settings)
            with _one_torch_thread():
                train(cfg, env=_env(cfg, ENVS))
            runs[key] = cfg
        return runs[key]

    return get


def _rollout(cfg: C.TrainConfig, skills: torch.Tensor) -> tuple[torch.Tensor, SkillRunner]:
    """The states s_0 … s_N (M, N + 1, S) of deterministic episodes with ``skills`` (M, width), and the runner."""
    env = _env(cfg, skills.shape[0])
    runner = build_run(dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, num_envs=env.num_envs)), env=env)
    runner.load(Path(cfg.run_dir) / f"model_{cfg.iterations}.pt", load_cfg={"actor": True, "encoder": True})
    policy = runner.get_inference_policy()
    with torch.inference_mode():
        env.reset()
        obs = env.set_skills(skills)
        states = [obs["state"].clone()]
        for _ in range(EPISODE):
            obs, _, _, extras = env.step(policy(obs))
            states.append(extras["next_state"].clone())
    return torch.stack(states, dim=1), runner


def _disc_skills(count: int = 64) -> torch.Tensor:
    """Half small, half large skills (SMALL, LARGE), in golden-angle spread directions."""
    radius = torch.cat((torch.linspace(*SMALL, count // 2), torch.linspace(*LARGE, count // 2)))
    angle = torch.arange(count) * (2 * math.pi * 0.618034)
    return torch.stack((radius * torch.cos(angle), radius * torch.sin(angle)), dim=1)


def _travel(states: torch.Tensor) -> torch.Tensor:
    """‖s_N − s_0‖ of the position, (M,)."""
    return torch.linalg.norm(states[:, -1, :2] - states[:, 0, :2], dim=1)


def _ratio(skills: torch.Tensor, distance: torch.Tensor) -> float:
    norm = torch.linalg.norm(skills, dim=1)
    return (distance[norm >= LARGE[0]].mean() / distance[norm <= SMALL[1]].mean()).item()


@pytest.mark.slow
def test_ours_matches_the_skill_and_lsd_always_goes_far(trained):
    skills = _disc_skills()
    small = torch.linalg.norm(skills, dim=1) <= SMALL[1]
    ours_states, ours = _rollout(trained("ours"), skills)
    lsd_states, _ = _rollout(trained("lsd"), skills)
    ours_distance, lsd_distance = _travel(ours_states), _travel(lsd_states)
    with torch.inference_mode():
        phi = ours.alg.encoder
        ours_error = torch.linalg.norm(phi(ours_states[:, -1]) - phi(ours_states[:, 0]) - skills, dim=1)

    # Ours: φ(s_N) − φ(s_0) lands near z (typically 5–10 % of |z|), and travel grows with |z| (ideal ratio 3,
    # typically 2.5–2.9 here).
    relative_error = (ours_error / torch.linalg.norm(skills, dim=1)).mean().item()
    assert relative_error < 0.25, f"Ours' latent error is {relative_error:.2f}·|z|"
    assert _ratio(skills, ours_distance) > 2.0, f"Ours' travel ratio large/small is {_ratio(skills, ours_distance):.2f}"
    # LSD: every skill drives at full speed (ideal ratio 1, typically 1.1–1.25 here).
    assert _ratio(skills, lsd_distance) < 1.6, f"LSD's travel ratio large/small is {_ratio(skills, lsd_distance):.2f}"
    assert lsd_distance[small].mean() > 1.5 * ours_distance[small].mean()


@pytest.mark.slow
def test_metra_goes_far_whatever_the_skill_norm(trained):
    """In the paper's comparison METRA shares the disc; its ‖Δφ‖ ≤ 1 per step bounds nothing in metres."""
    skills = _disc_skills()
    distance = _travel(_rollout(trained("metra"), skills)[0])
    most = 15.0 * 0.1 * EPISODE  # max_speed · dt · N
    # Typically 1.3 and 0.9 of the most.
    assert _ratio(skills, distance) < 1.6, f"METRA's travel ratio large/small is {_ratio(skills, distance):.2f}"
    assert distance.mean() > 0.6 * most, f"METRA travels {distance.mean():.1f} m of at most {most:.0f}"


def _unit_skills(count: int = 32) -> torch.Tensor:
    angle = torch.arange(count) * (2 * math.pi / count)
    return torch.stack((torch.cos(angle), torch.sin(angle)), dim=1)


@pytest.mark.slow
@pytest.mark.parametrize("method, settings", [
    ("ase", {"encoder_hidden": (64, 64)}),
    ("cassi", {"encoder_hidden": (64, 64), "ensemble_size": 2, "iterations": 120}),
])
def test_ase_and_cassi_on_xy_tell_skills_apart_but_travel_far_less_than_lsd(trained, method, settings):
    cfg = trained(method, "xy", **settings)
    prior = skill_prior(cfg.skill, method)
    skills = torch.eye(prior.width).repeat(8, 1) if prior.discrete else _unit_skills()
    states, runner = _rollout(cfg, skills)
    objective, encoder = runner.alg.objective, runner.alg.encoder
    steps = states.shape[1] - 1
    with torch.inference_mode():
        s, s_next = states[:, :-1].flatten(0, 1), states[:, 1:].flatten(0, 1)
        z = skills[:, None].expand(-1, steps, -1).flatten(0, 1)
        error = objective.skill_error(objective.embed(encoder, s, s_next), z).mean().item()
    # Chance: ASE's μᵀz of an uninformed encoder is 0 on average (error 1); CASSI's accuracy is 1/K (error 5/6).
    # Typically both are near 0.
    chance = 1.0 if method == "ase" else 1 - 1 / prior.width
    assert error < 0.6 * chance, f"{method}'s skill error {error:.2f} against {chance:.2f} by chance"
    # Typically each travels less than half of LSD's distance.
    distance = _travel(states).mean()
    lsd = _travel(_rollout(trained("lsd"), _disc_skills())[0]).mean()
    assert distance < 0.7 * lsd, f"{method} travels {distance:.1f} m, LSD {lsd:.1f} m"


@pytest.mark.slow
def test_dominic_on_velocity_learns_distinct_velocities_per_skill(trained):
    cfg = trained("dominic", "velocity", encoder_hidden=(64, 64))
    K = skill_prior(cfg.skill, "dominic").width
    skills = torch.eye(K).repeat(4, 1)
    states, runner = _rollout(cfg, skills)
    velocity = states[:, 1:, 2:4].mean(dim=1)  # the episode-mean velocity per world [m/s]
    per_skill = torch.stack([velocity[skills[:, k] > 0].mean(dim=0) for k in range(K)])
    gap = torch.cdist(per_skill, per_skill).fill_diagonal_(math.inf).min().item()
    # At the cap of 15 m/s six skills spaced evenly on the circle are 15 m/s apart; typically about 13 here.
    assert gap > 5.0, f"the closest two skills' mean velocities are {gap:.2f} m/s apart: {per_skill.tolist()}"
    # ... and the skills' successor features are those velocities.
    torch.testing.assert_close(runner.alg.encoder.psi, per_skill, atol=2.0, rtol=0.0)
