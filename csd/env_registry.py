"""The kinds of env a run trains in, built from the run's config.

The ANYmal-C env takes everything from ``TrainConfig.env``; the point mass, a test and teaching env, takes
its own settings (``PointMassEnv.settings()``), which checkpoints store beside the kind. Every other
module asks an env what it is instead of guessing. Each env class has:

* ``kind``: one of :data:`ENV_KINDS`;
* ``position_field`` / ``heading_field``: the ``state_slices`` keys of the base position and of the base
  quaternion (``None``: the env has no heading);
* ``settings()``: what rebuilds it beside the run's config;
* ``state_dict()`` / ``load_state_dict()``: its episodes, so that a resumed run continues them;
* ``reset()``: every world back to the start of an episode, with new skills.
"""

from __future__ import annotations

from typing import Any

from rsl_rl.env import VecEnv

from csd.config import TrainConfig
from csd.objectives import skill_prior

ANYMAL, POINT_MASS = "anymal", "pointmass"
ENV_KINDS = (ANYMAL, POINT_MASS)


def _check_kind(kind: str) -> None:
    if kind not in ENV_KINDS:
        raise ValueError(f"env kind {kind!r} is unknown; known: {', '.join(ENV_KINDS)}")


def build_env(cfg: TrainConfig, device: str, kind: str = ANYMAL, settings: dict[str, Any] | None = None) -> VecEnv:
    """An env of ``kind`` with ``cfg.env.num_envs`` worlds, episodes of ``cfg.env.episode_length`` steps, z as
    wide as the run's skill prior and the reset randomisation seeded with ``cfg.seed``."""
    _check_kind(kind)
    width = skill_prior(cfg.skill, cfg.objective.method).width
    if kind == ANYMAL:
        if settings:
            raise ValueError(f"the {ANYMAL} env takes its settings from the run's config, not {sorted(settings)}")
        from csd.anymal_env import AnymalEnv

        return AnymalEnv(cfg.env, skill_dim=width, device=device, seed=cfg.seed)
    from csd.pointmass import PointMassEnv

    return PointMassEnv(cfg.env.num_envs, episode_length=cfg.env.episode_length, skill_dim=width, device=device,
                        **(settings or {}))


def policy_dt(cfg: TrainConfig, kind: str, settings: dict[str, Any]) -> float:
    """[s] the policy step of an env of ``kind`` with ``settings`` (as a checkpoint stores them), without building it."""
    _check_kind(kind)
    return cfg.env.control.dt if kind == ANYMAL else float(settings["dt"])
