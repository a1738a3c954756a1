"""The env registry builds each kind of :class:`csd.skill_env.SkillEnv` from a run's config."""

from __future__ import annotations

import pytest

from csd.config import EnvConfig, TrainConfig
from csd.env_registry import DEFAULT_KIND, ENVS, build_env, env_class, policy_dt
from csd.pointmass import PointMassEnv
from csd.skill_env import SkillEnv


def test_every_kind_is_the_key_of_its_class_and_implements_the_contract():
    assert set(ENVS) == {"anymal", "pointmass"} and DEFAULT_KIND == "anymal"
    for kind, cls in ENVS.items():
        assert cls.kind == kind and issubclass(cls, SkillEnv) and not cls.__abstractmethods__


def test_an_unknown_kind_is_refused_with_the_known_ones():
    with pytest.raises(ValueError, match="'cube' is unknown; known: anymal, pointmass"):
        env_class("cube")


def test_the_point_mass_is_built_from_the_config_and_its_settings():
    cfg = TrainConfig(env=EnvConfig(num_envs=3, episode_length=7))
    env = build_env(cfg, "cpu", PointMassEnv.kind, {"dim": 3, "dt": 0.05})
    assert isinstance(env, PointMassEnv) and (env.num_envs, env.max_episode_length, env.dim) == (3, 7, 3)
    assert env.skill_dim == cfg.skill.skill_dim and env.settings()["dt"] == 0.05
    assert policy_dt(cfg, env.kind, env.settings()) == env.dt
    assert policy_dt(cfg, DEFAULT_KIND, {}) == cfg.env.control.dt


def test_the_anymal_env_takes_no_settings_beside_the_config():
    with pytest.raises(ValueError, match="takes its settings from the run's config, not \\['dim'\\]"):
        build_env(TrainConfig(env=EnvConfig(num_envs=1)), "cpu", DEFAULT_KIND, {"dim": 3})
