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

    base_position: slice
    """The ``state`` columns of the base position [m] in its world's frame, x and y first."""

    base_heading: slice | None
    """The ``state`` columns of the base orientation, a quaternion (x, y, z, w); ``None`` for an env without a heading."""

    unique_quat: bool
    """Whether that quaternion is kept to w ≥ 0 (``EnvConfig.unique_quat``); a goal state built from a state
    (:class:`csd.goal.GoalController`) follows the same convention."""

    base_velocity: slice | None
    """The ``state`` columns of the base's linear velocity [m/s], its planar velocity (x, y) first, in the frame the
    env states it in (the ANYmal-C's base frame); ``None`` where the state holds none (:meth:`planar_velocity`
    differences the position instead)."""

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
    def set_skill_hook(self, fn: SkillHook) -> None:
        """Install the skill hook ``fn(reset_mask, z)`` (a :class:`csd.env.skills.SkillSampler` in training, a
        :class:`csd.env.skills.SkillWriter` in evaluation), which writes new skills into ``z`` (num_envs, skill_dim)
        in place for the masked worlds; it is called for every world now (and the observations repacked) and for
        the worlds that reset after every step."""

    def set_skills(self, z: torch.Tensor) -> TensorDict:
        """Hold ``z`` (num_envs, skill_dim) as every world's skill, now and at every reset after, until
        :meth:`set_skill_hook` installs another hook (evaluation); returns the observations with it."""
        self.set_skill_hook(SkillWriter(z))
        return self.get_observations()

    def rewind(self, draw: int) -> None:
        """Reset every world from its spawn draw number ``draw`` (the constructor's reset is draw 0, each reset
        after it the next), so that an episode's spawns depend on (seed, world, draw) alone, not on the resets
        that ran in this env before: an evaluation then gives the same numbers alone or after another, at any
        episode length. An env whose resets draw nothing just resets."""
        self.reset()

    def planar_velocity(self, state: torch.Tensor, next_state: torch.Tensor) -> torch.Tensor:
        """(N, 2) [m/s] the base's planar velocity over the step from ``state`` to ``next_state`` (N, S): the
        :attr:`base_velocity` columns of ``next_state``, or the position's x, y difference over :attr:`dt`."""
        if self.base_velocity is not None:
            return next_state[:, self.base_velocity][:, :2]
        xy = self.base_position.start
        return (next_state[:, xy:xy + 2] - state[:, xy:xy + 2]) / self.dt

    def record_to(self, viewer: Any) -> None:
        """The recording hook: give ``viewer`` (a Newton viewer: ``newton.viewer.ViewerUSD``, ``ViewerViser`` …)
        the env's model, once, before :meth:`record_frame` logs its worlds; an env without a Newton scene is
        refused by name."""
        if self.scene is None:
            raise ValueError(f"the {self.kind} env has no Newton scene to record or show (the ANYmal env has one)")
        viewer.set_model(self.scene.model)

    def record_frame(self, viewer: Any) -> None:
        """Log every world as it is now into ``viewer`` (within its ``begin_frame`` / ``end_frame``), after
        :meth:`record_to`."""
        viewer.log_state(self.scene.state)

    @abstractmethod
    def reset(self) -> TensorDict:
        """Every world back to the start of an episode, with new skills; returns the observations."""

    @abstractmethod
    def state_dict(self) -> dict[str, torch.Tensor]:
        """The episodes in progress (copies), so that a resumed run continues them exactly."""

    @abstractmethod
    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore :meth:`state_dict` of an env of the same config in place; a mismatch is refused by name."""
