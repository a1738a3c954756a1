"""A checkpoint turned into a run ready for inference: its config, an env of its kind and the networks."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rsl_rl.models import MLPModel
from torch import nn

from csd.config import COMMAND_LINE, TrainConfig, resolve, resolve_device
from csd.env.contract import SkillEnv
from csd.env.registry import DEFAULT_KIND
from csd.env.skills import SkillPrior
from csd.goal import GoalController
from csd.learn.objectives import Objective, objective_class, skill_prior
from train.checkpoint import env_of, read_checkpoint, run_config
from train.skill_runner import SkillRunner, build_run

CPU_MAX_WORLDS = 64
"""Default cap on parallel worlds on the CPU (on CUDA the cap is the run's ``num_envs``)."""


@dataclass
class LoadedRun:
    """A checkpoint ready for inference: its config, an env of its kind and the deterministic actor and φ.

    Attributes:
        path: the checkpoint file (``None``: an untrained policy, :func:`untrained_run`).
        config: the run's resolved :class:`TrainConfig`, with the worlds and episodes of :attr:`env`.
        env: the env (``num_envs`` worlds, episodes of ``env.max_episode_length`` steps).
        actor: the policy (``actor(obs)`` is the deterministic action).
        encoder: the method's encoder (φ for ours, lsd and metra).
        objective: the method, as the runner computes its reward (N: the steps of :attr:`env`'s episodes).
        device: torch (and warp) device.
        iteration: training iterations of the checkpoint.
    """

    path: Path | None
    config: TrainConfig
    env: SkillEnv
    actor: MLPModel
    encoder: nn.Module
    objective: Objective
    device: str
    iteration: int

    @property
    def prior(self) -> SkillPrior:
        """The run's skill distribution (a checkpoint from before skill priors: the paper's disc)."""
        return skill_prior(self.config.skill, self.config.objective.method)

    @property
    def skill_dim(self) -> int:
        """The width of z (the number of skills for discrete skills)."""
        return self.prior.width

    @property
    def radius(self) -> float:
        return self.prior.radius

    @property
    def latent_space(self) -> bool:
        """Whether φ maps states into a latent space whose displacements are skills (Ours, LSD, METRA)."""
        return objective_class(self.config.objective.method).latent_space

    @property
    def dt(self) -> float:
        return float(self.env.dt)

    @property
    def position_columns(self) -> tuple[int, int]:
        s = self.env.base_position
        return s.start, s.stop

    def base_positions(self) -> np.ndarray:
        """Where every world's base is now, float (N, 3) [m], in its own world's frame."""
        p0 = self.position_columns[0]
        return self.env.get_observations()["state"][:, p0:p0 + 3].cpu().numpy()

    @property
    def quat_columns(self) -> tuple[int, int] | None:
        s = self.env.base_heading
        return None if s is None else (s.start, s.stop)

    def goal_controller(self, heading: bool) -> GoalController:
        """z = φ(s_goal) − φ(s) of this run's φ, for goals (x, y) or, with ``heading``, (x, y, yaw)."""
        return GoalController(self.encoder, self.position_columns, self.quat_columns if heading else None, self.radius,
                              self.prior.distribution == "sphere", self.env.unique_quat)

    @property
    def policy_dim(self) -> int:
        """Width of the policy observation without z."""
        return int(self.env.get_observations()["policy"].shape[-1]) - self.skill_dim

    def describe(self) -> dict:
        c = self.config
        return {"checkpoint": str(self.path), "iteration": self.iteration, "method": c.objective.method,
                "prior": c.skill.skill_prior, "skill_distribution": self.prior.distribution,
                "encoder_input": c.skill.encoder_input,
                "variant": c.variant, "env": self.env.kind,
                "robot": c.env.scene.robot if getattr(self.env, "scene", None) is not None else None, "skill_dim": self.skill_dim, "skill_radius": self.radius,
                "device": self.device, "num_envs": int(self.env.num_envs), "dt": self.dt,
                "spawn_yaw_range": c.env.spawn_yaw_range if self.quat_columns is not None else None}


def require_latent_space(cfg: TrainConfig, checkpoint: str | Path) -> None:
    """A ValueError naming the method unless the run's φ is a latent space to invert (goal tracking, export)."""
    method = cfg.objective.method
    if not objective_class(method).latent_space:
        kind = "discrete skills" if skill_prior(cfg.skill, method).discrete else "encoder of transitions, not states,"
        raise ValueError(f"{checkpoint} is a {method} run, whose {kind} give no latent space φ to invert for goal "
                         "tracking (ours, lsd and metra have one)")


def _build(cfg: TrainConfig, device: str, num_envs: int | None, episode_length: int | None, kind: str,
           settings: dict, env_fields: dict | None = None) -> tuple[TrainConfig, SkillEnv, SkillRunner]:
    """The run's config (a stored run's: :func:`csd.config.resolve` resolves its device alone) with ``num_envs``
    worlds and episodes of ``episode_length`` steps (defaults: the run's) and ``env_fields`` of its
    :class:`csd.config.EnvConfig` replaced, an env of ``kind`` and a runner of untrained networks on it
    (:func:`train.skill_runner.build_run`)."""
    n = int(num_envs if num_envs is not None else cfg.env.num_envs)
    length = int(episode_length if episode_length is not None else cfg.env.episode_length)
    if n <= 0 or length <= 0:
        raise ValueError(f"--num-envs and --steps must be > 0, got {n} and {length}")
    env_cfg = dataclasses.replace(cfg.env, num_envs=n, episode_length=length, **(env_fields or {}))
    cfg = resolve(dataclasses.replace(cfg, env=env_cfg, device=device), {"device": COMMAND_LINE}, stored=True).config
    runner = build_run(cfg, kind=kind, settings=settings)
    return cfg, runner.env, runner


def _loaded(path: Path | None, cfg: TrainConfig, env: SkillEnv, runner: SkillRunner, iteration: int) -> LoadedRun:
    runner.alg.eval_mode()
    alg = runner.alg
    return LoadedRun(path, cfg, env, alg.get_policy(), alg.encoder, alg.objective, cfg.device, iteration)


def load_run(checkpoint: str | Path, device: str = "auto", num_envs: int | None = None,
             episode_length: int | None = None, loaded: dict | None = None, env_fields: dict | None = None) -> LoadedRun:
    """Build the env of a checkpoint's run (``num_envs`` worlds, episodes of ``episode_length`` steps; defaults:
    the run's; ``env_fields``: its other env settings to replace, such as ``spawn_yaw_range``) and load the actor
    and φ into it (``loaded``: the checkpoint as already read). A checkpoint whose
    networks do not fit the env it describes is refused with the mismatching fields named (``SkillRunner.load``)."""
    path = Path(checkpoint)
    loaded = read_checkpoint(path) if loaded is None else loaded
    cfg, env, runner = _build(run_config(loaded, path), device, num_envs, episode_length, *env_of(loaded), env_fields)
    runner.load(path, load_cfg={"actor": True, "encoder": True}, loaded=loaded)
    return _loaded(path, cfg, env, runner, int(loaded.get("iter", 0)))


def untrained_run(cfg: TrainConfig, device: str = "auto", num_envs: int | None = None,
                  episode_length: int | None = None) -> LoadedRun:
    """:func:`load_run` of a run that has not trained yet: ``cfg``'s ANYmal env and freshly initialised networks."""
    return _loaded(None, *_build(cfg, device, num_envs, episode_length, DEFAULT_KIND, {}), 0)


def open_run(checkpoint: str | Path, device: str, num_envs: int | None, count: int, steps: int | None,
             loaded: dict | None = None, env_fields: dict | None = None) -> LoadedRun:
    """:func:`load_run` with as many worlds as rollouts (capped by the run's ``num_envs``, or by
    :data:`CPU_MAX_WORLDS` on the CPU) unless ``num_envs`` is given (``loaded``: the checkpoint as already read)."""
    device = resolve_device(device, name="--device")
    loaded = read_checkpoint(checkpoint) if loaded is None else loaded
    if num_envs is None:
        cap = run_config(loaded, checkpoint).env.num_envs if device != "cpu" else CPU_MAX_WORLDS
        num_envs = max(1, min(count, cap))
    return load_run(checkpoint, device, num_envs, steps, loaded=loaded, env_fields=env_fields)
