"""The env contract: what training, evaluation, checkpoints and the profiler rely on of an env, beside rsl-rl's
:class:`rsl_rl.env.VecEnv`.

The ANYmal-C env (:class:`csd.env.anymal.AnymalEnv`) and the point mass (:class:`csd.env.pointmass.PointMassEnv`)
implement it; :mod:`csd.env.registry` builds one by its :attr:`SkillEnv.kind`.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from csd.config import TrainConfig
from csd.env.skills import SkillHook, SkillWriter

if TYPE_CHECKING:
    from csd.env.scene import Scene

DISTANCE_MEAN = "/episode/distance_mean"
"""``extras["log"]`` key of the mean base xy distance [m] from spawn of the episodes that ended at this step."""
DISTANCE_MAX = "/episode/distance_max"
"""``extras["log"]`` key of the largest of those distances [m]."""


@dataclass(frozen=True)
class ActionMeaning:
    """What an env's actions command: ``offset + scale · action``, per action column.

    Attributes:
        target: ``"joint_position"``: joint position targets [rad] about a nominal pose (``offset``, the
            canonical joint order), as Isaac Lab's ``JointPositionAction`` with its default offset; ``"velocity"``: a
            velocity [m/s] (``offset`` zeros), which the env may still clip.
        offset: (num_actions,) what a zero action commands.
        scale: the command per unit action ([rad] or [m/s]).
    """

    target: Literal["joint_position", "velocity"]
    offset: tuple[float, ...]
    scale: float


class SkillEnv(VecEnv):
    """A vectorized env whose policy is conditioned on a skill z that the env holds and the trainer draws.

    Observation groups of :meth:`get_observations` and :meth:`step` (float32, batch ``num_envs``): ``policy``
    (proprioception ⊕ z), ``critic`` (policy ⊕ privileged ⊕ z), ``state`` (what the encoder φ sees, the columns
    named by :attr:`state_slices`) and ``skill`` (z, (num_envs, skill_dim)).

    ``step``'s ``extras`` carries ``time_outs`` (truncations, which PPO bootstraps), ``next_state`` (the true
    successor state of every world before any reset, so that no encoder transition crosses a reset) and ``log``
    (episode means of the worlds that ended, :data:`DISTANCE_MEAN` and :data:`DISTANCE_MAX` among them).
    """

    kind: ClassVar[str]
    """The env's name in :data:`csd.env.registry.ENVS` and in checkpoints."""

    position_field: ClassVar[str]
    """The :attr:`state_slices` key of the base position (its first two columns are x, y [m])."""

    heading_field: ClassVar[str | None]
    """The :attr:`state_slices` key of the base quaternion (x, y, z, w), ``None`` for an env without a heading."""

    skill_dim: int
    """The width of z."""

    dt: float
    """[s] The policy step."""

    state_slices: dict[str, slice]
    """The column slice of each named field of the ``state`` observation."""

    scene: Scene | None
    """The Newton scene the env steps; ``None`` for an env without one (nothing to record to USD)."""

    action_meaning: ActionMeaning
    """What the actions command (what an exported controller outputs)."""

    episode_length_buf: torch.Tensor
    """(num_envs,) integer: policy steps into each world's episode. A caller may write it in place (a fresh run
    starts every world at a random point of its first episode); the next step reads what it holds."""

    @classmethod
    @abstractmethod
    def from_config(cls, cfg: TrainConfig, skill_dim: int, device: str, settings: dict[str, Any]) -> SkillEnv:
        """The env of a run: ``cfg.env.num_envs`` worlds, episodes of ``cfg.env.episode_length`` steps, z of
        ``skill_dim`` columns, and ``settings`` (:meth:`settings` of the env the run trained in)."""

    @classmethod
    @abstractmethod
    def policy_dt(cls, cfg: TrainConfig, settings: dict[str, Any]) -> float:
        """[s] :attr:`dt` of the env :meth:`from_config` builds, without building it."""

    @abstractmethod
    def settings(self) -> dict[str, Any]:
        """What rebuilds this env beside the run's config (JSON-serialisable); a checkpoint stores it with :attr:`kind`."""

    @abstractmethod
    def set_skill_sampler(self, fn: SkillHook) -> None:
        """Install ``fn(reset_mask, z)``, which writes new skills into ``z`` (num_envs, skill_dim) in place for the
        masked worlds; it is called for every world now (and the observations repacked) and for the worlds that
        reset after every step."""

    def set_skills(self, z: torch.Tensor) -> TensorDict:
        """Hold ``z`` (num_envs, skill_dim) as every world's skill, now and at every reset after, until
        :meth:`set_skill_sampler` installs a hook again (evaluation); returns the observations with it."""
        self.set_skill_sampler(SkillWriter(z))
        return self.get_observations()

    @abstractmethod
    def reset(self) -> TensorDict:
        """Every world back to the start of an episode, with new skills; returns the observations."""

    @abstractmethod
    def state_dict(self) -> dict[str, torch.Tensor]:
        """The episodes in progress (copies), so that a resumed run continues them exactly."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore :meth:`state_dict` of an env of the same config in place; a mismatch is refused by name."""
