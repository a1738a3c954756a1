"""The env registry builds each kind of :class:`csd.env.contract.SkillEnv` from a run's config; the point mass keeps
the contract as the ANYmal env does (tests/test_env.py)."""

from __future__ import annotations

import pytest
import torch

from csd.config import EnvConfig, TrainConfig
from csd.env.anymal import AnymalEnv
from csd.env.contract import SkillEnv
from csd.env.pointmass import PointMassEnv
from csd.env.registry import DEFAULT_KIND, ENVS, build_env, env_class, policy_dt


def test_the_kinds_checkpoints_name_build_their_envs():
    """The kinds are stored in checkpoints, so each name stays bound to its class."""
    assert DEFAULT_KIND == "anymal"
    assert {kind: env_class(kind) for kind in ("anymal", "pointmass")} == {"anymal": AnymalEnv, "pointmass": PointMassEnv}
    assert set(ENVS) == {"anymal", "pointmass"}
    for cls in ENVS.values():
        assert issubclass(cls, SkillEnv) and not cls.__abstractmethods__


def test_an_unknown_kind_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match="'cube' is unknown; known: anymal, pointmass"):
        env_class("cube")


def test_the_point_mass_is_built_from_the_config_and_its_settings():
    cfg = TrainConfig(env=EnvConfig(num_envs=3, episode_length=7))
    env = build_env(cfg, "cpu", 5, PointMassEnv.kind, {"dim": 3, "dt": 0.05})
    assert isinstance(env, PointMassEnv) and (env.num_envs, env.max_episode_length, env.dim) == (3, 7, 3)
    assert env.skill_dim == 5 and env.get_observations()["skill"].shape == (3, 5) and env.settings()["dt"] == 0.05
    assert policy_dt(cfg, env.kind, env.settings()) == env.dt
    assert policy_dt(cfg, DEFAULT_KIND, {}) == cfg.env.control.dt


def test_the_anymal_env_takes_no_settings_beside_the_config():
    with pytest.raises(ValueError, match="takes its settings from the run's config, not \\['dim'\\]"):
        build_env(TrainConfig(env=EnvConfig(num_envs=1)), "cpu", 2, DEFAULT_KIND, {"dim": 3})


def test_the_point_mass_holds_set_skills_through_resets_and_commands_the_velocity_it_declares():
    env = PointMassEnv(3, episode_length=2, skill_dim=2)
    z = torch.tensor([[1.0, -2.0], [3.0, 4.0], [-5.0, 0.5]])
    assert torch.equal(env.set_skills(z)["skill"], z)
    a = torch.tensor([[0.1, -0.2], [0.3, 0.0], [-0.05, 0.4]])  # inside the clip and the speed cap
    meaning = env.action_meaning
    assert (meaning.target, meaning.offset, meaning.scale) == ("velocity", (0.0, 0.0), env.max_speed)
    env.step(a)
    torch.testing.assert_close(env.vel, torch.tensor(meaning.offset) + meaning.scale * a)
    obs, _, done, _ = env.step(a)  # the episode's last step: every world resets
    assert done.tolist() == [1.0, 1.0, 1.0] and torch.equal(obs["skill"], z)
