"""Shared test fixtures: the repository root, the reference data directory, a quiet Warp, a 64-world
ANYmal training runner and its rollout step, and a log of the torch ops a block dispatches."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import warp as wp
from torch.utils._python_dispatch import TorchDispatchMode

REPO = Path(__file__).resolve().parent.parent

wp.config.quiet = True


class _OpLog(TorchDispatchMode):
    """``with _OpLog() as log:`` records in ``log.funcs`` every aten op the block dispatches, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.funcs: list = []

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.funcs.append(func)
        return func(*args, **(kwargs or {}))


@pytest.fixture
def op_log() -> type[_OpLog]:
    """The op-recording dispatch mode (a class: one instance per ``with`` block)."""
    return _OpLog


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """Reference data (only the URDF comparison reads it): $CSD_TEST_SHARED, default <repo>/../shared."""
    return Path(os.environ.get("CSD_TEST_SHARED", REPO.parent / "shared"))


@pytest.fixture
def anymal_runner():
    """``make(device)`` → ``(env, runner)``: a training runner on a 64-world ANYmal env with 8-step
    episodes, its skill sampler set, as ``csd train`` builds them."""

    def make(device: str):
        from csd.config import EnvConfig, TrainConfig
        from csd.env_registry import build_env
        from csd.skills import SkillSampler
        from train.runner import SkillRunner

        cfg = TrainConfig(env=EnvConfig(num_envs=64, episode_length=8), device=device)
        env = build_env(cfg, device)
        sampler = SkillSampler(cfg.skill.skill_dim, cfg.skill.skill_radius, 0, env.device)
        env.set_skill_sampler(sampler)
        return env, SkillRunner(env, cfg, None, device, sampler)

    return make


@pytest.fixture
def rollout_step(anymal_runner):
    """``make(device)`` → ``(step, obs, stats)``: the runner's rollout step on :func:`anymal_runner`'s env
    (act → env.step → process_env_step → episode statistics, as ``SkillRunner.learn`` runs it), its
    first observation and the episode statistics it adds to."""

    def make(device: str):
        from train.episodes import EpisodeStats

        env, runner = anymal_runner(device)
        stats = EpisodeStats()

        def step(obs):
            actions = runner.alg.act(obs)
            obs, rewards, dones, extras = env.step(actions)
            runner.alg.process_env_step(obs, rewards, dones, extras)
            stats.add(extras["log"], dones)
            return obs

        return step, env.get_observations(), stats

    return make
