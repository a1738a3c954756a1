"""A batched point mass in torch, a :class:`csd.env.contract.SkillEnv` as the ANYmal-C env is.

Each world is a point in R^dim that moves with the commanded velocity v = max_speed·clip(a, −1, 1),
capped at ‖v‖ ≤ max_speed so that no direction is faster than another, for ``dt`` per policy step:
s′ = s + v·dt. Episodes last ``episode_length`` steps and only end by time-out. The only extrinsic
reward is a small action penalty, −action_penalty·‖clip(a)‖² per step (at most 0.2 at the defaults):
against LSD's raw reward Δφᵀz (up to max_speed·dt·R per step, R = ``SkillConfig.skill_radius``) it is a
regulariser, not a task. For Ours (reward ≤ 1) it is what makes the agent prefer the slowest motion
that matches z, as the paper's extrinsic regularisers do on the robot.

It is small enough to train on a CPU in a minute, which is what the learning tests use it for.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict

from csd.config import TrainConfig
from csd.env.contract import DISTANCE_MAX, DISTANCE_MEAN, ActionMeaning, SkillEnv
from csd.env.skills import SkillHook


@dataclass(frozen=True)
class PointMassSettings:
    """What a point mass is, beside the run's world count, episode length and width of z.

    Attributes:
        dim: the dimension of the space the point moves in.
        max_speed: [m/s] the velocity cap.
        dt: [s] the policy step.
        action_penalty: [1/step] weight of −‖clip(a)‖² in the extrinsic reward.
        state_velocity: append the velocity to the state (for encoders that read the velocity).
    """

    dim: int = 2
    max_speed: float = 15.0
    dt: float = 0.1
    action_penalty: float = 0.1
    state_velocity: bool = False

    def __post_init__(self) -> None:
        if self.max_speed <= 0 or self.dt <= 0:
            raise ValueError(f"PointMassEnv.max_speed and dt must be > 0, got {self.max_speed} and {self.dt}")


class PointMassEnv(SkillEnv):
    """N point masses. Observation groups (all float32, batch N):

    * ``policy``: last velocity / max_speed (dim) ⊕ z (d)
    * ``critic``: last velocity / max_speed (dim), elapsed fraction of the episode (1) ⊕ z (d)
    * ``state``: position [m] (dim), what φ sees; ``state_slices["pos"]`` selects it; with
      ``state_velocity`` followed by the last velocity [m/s] (dim), ``state_slices["vel"]``
    * ``skill``: z (d)

    Every call returns fresh tensors, so an observation rsl-rl still holds is never overwritten.

    Args:
        num_envs: N, the number of worlds.
        episode_length: policy steps per episode.
        skill_dim: d, the width of z.
        settings: the point mass's own settings.
        device: torch device.
    """

    kind = "pointmass"
    base_heading = None
    unique_quat = False
    scene = None  # no Newton scene: nothing to record to USD

    def __init__(
        self,
        num_envs: int,
        episode_length: int = 50,
        skill_dim: int = 2,
        settings: PointMassSettings = PointMassSettings(),
        device: str = "cpu",
    ) -> None:
        if num_envs <= 0:
            raise ValueError(f"PointMassEnv.num_envs must be > 0, got {num_envs}")
        if episode_length <= 0:
            raise ValueError(f"PointMassEnv.episode_length must be > 0, got {episode_length}")
        self.cfg = settings
        dim, state_velocity = settings.dim, settings.state_velocity
        self.num_envs = num_envs
        self.num_actions = dim
        self.max_episode_length = episode_length
        self.device = device
        self.skill_dim = skill_dim
        self.dim = dim
        self.max_speed = settings.max_speed
        self.dt = settings.dt
        self.action_penalty = settings.action_penalty
        self.state_velocity = state_velocity
        # The velocity before step's clip of each action to ±1 and cap of the speed at max_speed.
        self.action_meaning = ActionMeaning("velocity", (0.0,) * dim, self.max_speed)
        self.state_slices = {"pos": slice(0, dim)} | ({"vel": slice(dim, 2 * dim)} if state_velocity else {})
        self.base_position, self.base_velocity = self.state_slices["pos"], self.state_slices.get("vel")
        self.pos = torch.zeros(num_envs, dim, device=device)
        self.start_pos = torch.zeros(num_envs, dim, device=device)
        self.vel = torch.zeros(num_envs, dim, device=device)
        self.episode_length_buf = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.skill = torch.zeros(num_envs, skill_dim, device=device)
        self._skill_hook: SkillHook | None = None

    @classmethod
    def from_config(cls, cfg: TrainConfig, skill_dim: int, device: str, settings: dict[str, Any]) -> PointMassEnv:
        return cls(cfg.env.num_envs, cfg.env.episode_length, skill_dim, PointMassSettings(**settings), device)

    @classmethod
    def policy_dt(cls, cfg: TrainConfig, settings: dict[str, Any]) -> float:
        return float(settings["dt"])

    def settings(self) -> dict:
        """:class:`PointMassSettings` as a dict: what a checkpoint stores to rebuild this env."""
        return dataclasses.asdict(self.cfg)

    def set_skill_hook(self, fn: SkillHook) -> None:
        """Install the skill hook; it draws for every world now and for the reset worlds after each step."""
        self._skill_hook = fn
        fn(torch.ones(self.num_envs, dtype=torch.bool, device=self.device), self.skill)

    def reset(self) -> TensorDict:
        """Reset every world to the origin and draw new skills."""
        self._reset(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        return self.get_observations()

    def get_observations(self) -> TensorDict:
        z = self.skill.clone()
        vel = self.vel / self.max_speed
        progress = (self.episode_length_buf.float() / self.max_episode_length)[:, None]
        return TensorDict(
            {
                "policy": torch.cat((vel, z), dim=1),
                "critic": torch.cat((vel, progress, z), dim=1),
                "state": self._state(),
                "skill": z,
            },
            batch_size=[self.num_envs],
            device=self.device,
        )

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        a = actions.clamp(-1.0, 1.0)
        v = self.max_speed * a
        speed = torch.linalg.norm(v, dim=1, keepdim=True)
        v = v * torch.clamp(self.max_speed / speed.clamp_min(1e-12), max=1.0)
        self.pos = self.pos + v * self.dt
        self.vel = v
        self.episode_length_buf = self.episode_length_buf + 1
        reward = -self.action_penalty * a.square().sum(dim=1)
        time_out = self.episode_length_buf >= self.max_episode_length
        done = time_out.float()
        count = done.sum().clamp(min=1.0)
        distance = torch.linalg.norm(self.pos - self.start_pos, dim=1) * done
        extras = {
            "time_outs": done.clone(),
            "next_state": self._state(),
            "log": {DISTANCE_MEAN: distance.sum() / count, DISTANCE_MAX: distance.max()},
        }
        self._reset(time_out)
        return self.get_observations(), reward, done, extras

    def _state(self) -> torch.Tensor:
        return torch.cat((self.pos, self.vel), dim=1) if self.state_velocity else self.pos.clone()

    def _reset(self, mask: torch.Tensor) -> None:
        keep = (~mask)[:, None].float()
        self.pos = self.pos * keep
        self.start_pos = self.start_pos * keep
        self.vel = self.vel * keep
        self.episode_length_buf = torch.where(mask, 0, self.episode_length_buf)
        if self._skill_hook is not None:
            self._skill_hook(mask, self.skill)

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything a step depends on, so a resumed run continues exactly."""
        return {
            "pos": self.pos.clone(), "start_pos": self.start_pos.clone(), "vel": self.vel.clone(),
            "episode_length_buf": self.episode_length_buf.clone(), "skill": self.skill.clone(),
        }

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        for name in ("pos", "start_pos", "vel", "episode_length_buf", "skill"):
            current = getattr(self, name)
            if state[name].shape != current.shape:
                raise ValueError(
                    f"PointMassEnv state {name!r} has shape {tuple(state[name].shape)}, this env {tuple(current.shape)}"
                )
        self.pos = state["pos"].to(self.device).clone()
        self.start_pos = state["start_pos"].to(self.device).clone()
        self.vel = state["vel"].to(self.device).clone()
        self.episode_length_buf = state["episode_length_buf"].to(self.device).clone()
        self.skill.copy_(state["skill"])
