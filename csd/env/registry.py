"""The kinds of env a run trains in, by their :attr:`csd.env.contract.SkillEnv.kind`, built from the run's config.

The ANYmal-C env takes everything from ``TrainConfig.env``; the point mass, a test and teaching env, takes
its own settings (``PointMassEnv.settings()``), which checkpoints store beside the kind.
"""

from __future__ import annotations

from typing import Any

from csd.config import TrainConfig
from csd.env.anymal import AnymalEnv
from csd.env.contract import SkillEnv
from csd.env.pointmass import PointMassEnv

ENVS: dict[str, type[SkillEnv]] = {cls.kind: cls for cls in (AnymalEnv, PointMassEnv)}
"""Every env class by its kind."""
DEFAULT_KIND = AnymalEnv.kind
"""The env of ``csd train`` (and of a checkpoint that predates the env record and is not the point mass's)."""


def env_class(kind: str) -> type[SkillEnv]:
    """The env class of ``kind``; an unknown kind is refused with the known ones named."""
    if kind not in ENVS:
        raise ValueError(f"env kind {kind!r} is unknown; known: {', '.join(ENVS)}")
    return ENVS[kind]


def build_env(cfg: TrainConfig, device: str, skill_dim: int, kind: str = DEFAULT_KIND,
              settings: dict[str, Any] | None = None) -> SkillEnv:
    """An env of ``kind`` with ``cfg.env.num_envs`` worlds, episodes of ``cfg.env.episode_length`` steps, z of
    ``skill_dim`` columns (the width of the run's skill prior, which the learning side chooses) and (the ANYmal
    env) the reset randomisation seeded with ``cfg.seed``."""
    return env_class(kind).from_config(cfg, skill_dim, device, settings or {})


def policy_dt(cfg: TrainConfig, kind: str, settings: dict[str, Any]) -> float:
    """[s] the policy step of an env of ``kind`` with ``settings`` (as a checkpoint stores them), without building it."""
    return env_class(kind).policy_dt(cfg, settings)
