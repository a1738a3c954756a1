"""The worlds ``csd play`` steps: the skills its controls ask for, one policy step at a time, and what a
viewer shows of each step (base speed, intrinsic reward, distance to the goal; where each base is)."""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from csd.config import EnvConfig, SceneConfig, TrainConfig, with_robot_defaults
from csd.config.play import Mode, PlayConfig
from csd.policies import SHIPPED, checkpoint_file
from train.checkpoint import read_checkpoint, require_robot, run_config
from train.evaluation.loading import LoadedRun, load_run, require_latent_space, untrained_run


@dataclass(frozen=True)
class Controls:
    """What the worlds are asked to do; the fields are :class:`PlayConfig`'s of the same names."""

    mode: Mode = "skill"
    direction_deg: float = 0.0
    magnitude: float = 1.0
    heading: float = 0.0
    skill_index: int = 0
    goal: tuple[float, ...] = (2.0, 0.0)

    @classmethod
    def of(cls, cfg: PlayConfig) -> Controls:
        return cls(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cls)})


@dataclass(frozen=True)
class Telemetry:
    """One policy step: averaged over the worlds, the base speed [m/s] (horizontal, base frame), the intrinsic
    reward r_int of (s_t, s_t+1, z) and the distance [m] from the base to the goal (``None`` outside goal mode);
    per world, which ones started over in it (``restarted``, bool (N,))."""

    speed: float
    intrinsic_reward: float
    goal_distance: float | None
    restarted: np.ndarray


PLOTS = {"base speed [m/s]": "speed", "r_int": "intrinsic_reward", "distance to goal [m]": "goal_distance"}
"""The live plots and the :class:`Telemetry` field each shows."""


def open_policy(cfg: PlayConfig) -> LoadedRun:
    """The run ``cfg`` plays (``--checkpoint``: a file or the shipped policy; empty: an untrained Ours 2-D policy,
    said on stderr) with ``cfg.num_envs`` worlds."""
    length = cfg.episode_length or None
    path = checkpoint_file(cfg.checkpoint) if cfg.checkpoint else None
    if path is None:
        print("csd play: --checkpoint '': playing an untrained policy", file=sys.stderr)
        scene = SceneConfig(robot=cfg.robot) if cfg.robot else SceneConfig()
        trained = with_robot_defaults(TrainConfig(env=EnvConfig(scene=scene)), given=())
        run = untrained_run(trained, cfg.device, cfg.num_envs, length)
    else:
        loaded = read_checkpoint(path)
        if cfg.checkpoint == SHIPPED and cfg.robot and cfg.robot != (trained := run_config(loaded, path).env.scene.robot):
            raise ValueError(f"--robot {cfg.robot}: the policy csd ships walks the {trained}; pass "
                             f"--checkpoint '' for an untrained policy of the {cfg.robot}, or a checkpoint of it")
        require_robot(cfg.robot, loaded, path)
        run = load_run(path, cfg.device, cfg.num_envs, length, loaded=loaded)
    if run.env.scene is None:
        raise ValueError(f"{path} is a {run.env.kind} run; csd play shows the Newton scene of the ANYmal env")
    if cfg.mode == "goal":
        require_latent_space(run.config, path or "the untrained policy")
    return run


def describe_policy(run: LoadedRun) -> str:
    """The policy in words: its robot, method, skills and checkpoint (a run in training: its directory)."""
    prior = run.prior
    what = f"{run.config.objective.method} {prior.width}-{'skill' if prior.discrete else 'D'}"
    return (f"{run.config.env.scene.robot}, {what}, "
            f"{'untrained' if run.path is None else f'{run.path.name}, iteration {run.iteration}'}")


class Player:
    """Steps a loaded run's worlds with the skills that :attr:`controls` asks for, recomputed every step.

    ``skill``: every world gets z = R·m·u, u the unit vector at ``direction_deg`` in the latent plane (lifted by
    ``heading`` into the third dimension for 3-D skills; a unit-length prior takes u itself); ``spread``: world i
    turns u by 2π·i/N; ``goal``: z = φ(s_goal) − φ(s_t) (:class:`csd.goal.GoalController`, as ``csd eval goal``
    closes the loop), the goal from each world's spawn. Discrete skills: ``skill_index``, or world i's i mod K.
    """

    def __init__(self, run: LoadedRun, controls: Controls) -> None:
        self.run, self.objective, self.controls = run, run.objective, controls
        self.env = run.env
        self.prior = run.prior
        self.has_heading = run.skill_dim == 3 and run.quat_columns is not None
        self.goal_controller = run.goal_controller(self.has_heading) if run.latent_space else None
        self.steps = 0
        self.z = torch.zeros(self.env.num_envs, run.skill_dim, device=run.device)
        """The skills in the observations the policy acted on at the last step, float (N, d)."""
        self.reset()

    @property
    def time(self) -> float:
        """[s] simulated since the start (a reset does not turn it back: a recording's clock runs on)."""
        return self.steps * self.run.dt

    def reset(self) -> None:
        """Every world back to its spawn."""
        with torch.inference_mode():
            self.env.reset()

    def base_positions(self) -> np.ndarray:
        """Where every world's base is, float (N, 3) [m], in its own world's frame."""
        return self.run.base_positions()

    def goal(self) -> torch.Tensor:
        """The goal of every world, float (N, 2 | 3): x, y [m] and, for 3-D skills with a heading, the yaw [rad]."""
        g = self.controls.goal
        values = [g[0], g[1]] + ([math.radians(g[2])] if self.has_heading and len(g) == 3 else [])
        return torch.tensor(values, device=self.run.device).expand(self.env.num_envs, -1)

    def skills(self, state: torch.Tensor) -> torch.Tensor:
        """The z, float (N, d), that :attr:`controls` asks for in the raw states (N, S)."""
        c, N, prior = self.controls, self.env.num_envs, self.prior
        if c.mode == "goal":
            if self.goal_controller is None:
                raise ValueError(f"goal mode needs a latent space φ; this is a {self.run.config.objective.method} run")
            return self.goal_controller(state, self.goal())
        spread = c.mode == "spread"
        index = torch.arange(N, device=state.device)
        if prior.discrete:
            return F.one_hot(index % prior.width if spread else torch.full_like(index, c.skill_index % prior.width),
                             prior.width).float()
        angle = math.radians(c.direction_deg) + (2 * math.pi / N) * index * float(spread)
        planar = math.sqrt(1.0 - c.heading**2) if prior.width == 3 else 1.0
        u = [planar * torch.cos(angle), planar * torch.sin(angle)]
        if prior.width == 3:
            u.append(torch.full_like(angle, c.heading))
        u = torch.stack(u, dim=1)
        return u if prior.distribution == "sphere" else prior.radius * c.magnitude * u

    def apply_controls(self) -> TensorDict:
        """Write the skills of :attr:`controls` into every world and return the observations the policy acts on."""
        with torch.inference_mode():
            return self.env.set_skills(self.skills(self.env.get_observations()["state"]))

    def step(self) -> Telemetry:
        """One policy step of every world under :attr:`controls`."""
        obs = self.apply_controls()
        with torch.inference_mode():
            state, z = obs["state"].clone(), obs["skill"].clone()
            self.z = obs["policy"][:, -self.run.skill_dim:].clone()
            _, _, dones, extras = self.env.step(self.run.actor(obs))
            after = extras["next_state"]
            r_int = self.objective.intrinsic_reward(self.objective.embed(self.run.encoder, state, after), z)
            p0 = self.run.position_columns[0]
            speed = torch.linalg.vector_norm(self.env.planar_velocity(state, after), dim=1)
            distance = (float(torch.linalg.vector_norm(after[:, p0:p0 + 2] - self.goal()[:, :2], dim=1).mean())
                        if self.controls.mode == "goal" else None)
        self.steps += 1
        return Telemetry(float(speed.mean()), float(r_int.mean()), distance, dones.bool().cpu().numpy())
