"""The vectorized legged-robot environment (the ANYmal-C by default, any robot of ``robots/``): an rsl-rl ``VecEnv`` over N Newton worlds.

Here the step's warp buffers (:class:`kernels.data.Data`) meet torch: every buffer is a warp array allocated
once, and the torch tensors handed to rsl-rl are zero-copy views of them, bound once. (Outside the step warp
meets torch too: the scene copies its arrays into a checkpoint's tensors, and tools read the env's buffers,
``csd profile`` the solver's iteration counts, ``tools/gains.py`` the joint state.) One policy step:

1. the torch actions are copied into the warp ``actions`` buffer (the only copy);
2. physics (captured once as a CUDA graph on CUDA): action → PD target, then ``substeps`` × (PD
   torques, solver substep), then the contact update;
3. the successor state s_{t+1} is packed (``next_state``, before any reset), rewards and
   terminations are computed, the finished episodes are logged, done worlds are reset by mask, the
   skill hook draws new skills for them, and the observations are packed.

Observation buffers alternate between two sets, so the TensorDict returned by the previous step stays
intact until rsl-rl has copied it into its rollout storage (the contract of ``VecEnv.step``).
Nothing in the step reads device memory on the host.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from typing import Any

import torch
import warp as wp
from tensordict import TensorDict

from csd.checks import check_device
from csd.config import EnvConfig, TrainConfig
from csd.env.contract import DISTANCE_MAX, DISTANCE_MEAN, ActionMeaning, SkillEnv
from csd.env.skills import SkillHook
from csd.timing import StageTimer, untimed
from kernels import observations as obs_k
from kernels import pd, reset, rewards, terminations
from kernels.constants import RunConstants
from kernels.data import Data, Observations
from kernels.layout import NUM_JOINTS

# The buffers that carry an episode from one step to the next (the rest are rewritten before they are
# read; the observations are repacked from these): with the scene's state, what state_dict() saves.
_CARRIED = ("actions", "prev_actions", "prev_joint_vel", "feet_air_time", "episode_sums", "episode_length",
            "reset_count", "nonfinite_count", "spawn_xy", "contact_force")


class AnymalEnv(SkillEnv):
    """N worlds of one robot of ``robots/`` (``cfg.scene.robot``) on flat ground, stepped at 50 Hz with a 400 Hz PD loop.

    Args:
        cfg: environment configuration (scene, control, rewards, episodes).
        skill_dim: width of the skill z appended to the policy and critic observations.
        device: ``"cpu"`` or ``"cuda:N"``; warp and torch share it.
        seed: seed of the reset randomisation.

    ``step`` returns the same tensors every step (observations alternate between two buffer sets),
    refilled in place: the observations, rewards, dones and every tensor of ``extras``, ``"log"``
    included. A caller that keeps a value past the next step clones it.
    """

    kind = "anymal"
    base_position, base_heading, base_velocity = (obs_k.slices(obs_k.STATE_FIELDS)[name]
                                                  for name in ("base_pos", "base_quat", "base_lin_vel"))

    def __init__(self, cfg: EnvConfig, skill_dim: int = 2, device: str = "cpu", seed: int = 0) -> None:
        self.cfg = cfg
        self.device = check_device(device)
        self.num_envs = cfg.num_envs
        self.num_actions = NUM_JOINTS
        self.max_episode_length = cfg.episode_length
        self.skill_dim = skill_dim
        self.dt = cfg.control.dt
        self.reward_terms = rewards.TERMS
        self.state_slices = obs_k.slices(obs_k.STATE_FIELDS)
        self._skill_hook: SkillHook | None = None
        self._parity = 0
        dev = self._wp_device = wp.get_device(device)

        # Newton loads in seconds: imported here, not with the module, which the env registry (and so every
        # command's parser) imports for the class's kind.
        from csd.env.scene import Scene

        self.scene = s = Scene(cfg.scene, world_count=cfg.num_envs, device=device, armature=cfg.control.armature)
        if abs(s.physics_dt - cfg.control.sim_dt) > 1e-9:
            raise ValueError(
                f"ControlConfig.sim_dt: {cfg.control.sim_dt} s differs from the scene's physics step "
                f"{s.physics_dt} s ({s.usd_path})"
            )
        W = self.num_envs
        robot = s.robot
        self.action_meaning = ActionMeaning("joint_position", tuple(float(q) for q in robot.nominal_q),
                                            cfg.control.action_scale)

        c = cfg.control
        self.m = m = RunConstants()
        m.q_index, m.qd_index = s.joint_q_index, s.joint_qd_index
        m.q_nom = wp.array(robot.nominal_q, dtype=wp.float32, device=dev)
        m.base_com = wp.vec3(*s.model.body_com.numpy()[s.base_body].tolist())
        m.action_scale, m.kp, m.kd = c.action_scale, c.kp, c.kd
        drives = robot.drives
        m.saturation_effort = wp.array([d.saturation_effort for d in drives], dtype=wp.float32, device=dev)
        m.effort_limit = wp.array([d.effort_limit for d in drives], dtype=wp.float32, device=dev)
        m.motor_velocity_limit = wp.array([d.velocity_limit if c.actuator == "dc" else math.inf for d in drives],
                                          dtype=wp.float32, device=dev)
        m.dt = self.dt
        m.contact_threshold = cfg.contact_threshold
        m.weights = wp.array(rewards.weight_vector(cfg.reward_terms, cfg.reward_weights, self.dt), dtype=wp.float32,
                             device=dev)
        m.base_height_target = cfg.base_height_target
        m.joint_vel_limit = min(d.velocity_limit for d in drives)
        m.joint_vel_excess_max = cfg.joint_vel_excess_max or math.inf
        m.air_time_target = cfg.air_time_target
        m.max_episode_length = self.max_episode_length
        m.terminate_on_base_contact = cfg.terminate_on_base_contact
        m.unique_quat = self.unique_quat = cfg.unique_quat
        m.seed = seed
        m.spawn_height, m.spawn_xy_range = cfg.spawn_height, cfg.spawn_xy_range
        m.spawn_yaw_range, m.joint_noise = cfg.spawn_yaw_range, cfg.joint_noise

        self.d = d = Data.around(s.joint_q_2d, s.joint_qd_2d, s.joint_f_2d, s.contact_force)
        # Two observation sets, each with its own skills: a reset's new skill must not reach the
        # TensorDict rsl-rl still holds for the step that ended the episode.
        self._obs = [Observations.zeros(W, skill_dim, dev) for _ in range(2)]

        # Torch views, bound once.
        t = wp.to_torch
        self._actions_t = t(d.actions)
        self._reward_t = t(d.reward)
        self._done_t = t(d.done)
        self._time_out_t = t(d.time_out)
        self._reset_mask_t = t(d.reset_mask)
        self._episode_sums_t = t(d.episode_sums)
        self._terms_t = t(d.terms)
        self._next_state_t = t(d.next_state)
        self._spawn_xy_t = t(d.spawn_xy)
        self.episode_length_buf = t(d.episode_length)
        self._overflow_bits_t = t(s.overflow_bits)
        self._skills_t = [t(o.skill) for o in self._obs]
        self._obs_t = [
            TensorDict({"policy": t(o.policy), "critic": t(o.critic), "state": t(o.state), "skill": z},
                       batch_size=[W], device=device)
            for o, z in zip(self._obs, self._skills_t, strict=True)
        ]
        self._base_xy_t = self._next_state_t[:, self.base_position][:, :2]
        # extras["log"] (see _log): per reward term, the distance mean, the length and the fall fraction
        # (means over the ended worlds), then the distance max and overflows.
        log_keys = [f"/episode_reward/{name}" for name in self.reward_terms]
        log_keys += [DISTANCE_MEAN, "/episode/length_mean", "/episode/fall_fraction", DISTANCE_MAX,
                     "/solver/overflow_worlds_max"]
        self._log_buf = torch.zeros(len(log_keys), device=device)
        self._extras = {
            "time_outs": self._time_out_t,
            "log": dict(zip(log_keys, self._log_buf.unbind(0), strict=True)),
            "next_state": self._next_state_t,
        }

        # Warp work runs on torch's current stream, so torch reads of the views are ordered after it.
        self._stream = wp.stream_from_torch(torch.cuda.current_stream(dev.ordinal)) if dev.is_cuda else None
        self._graph = None
        # Profiling hooks: off, physics runs launch by launch instead of replaying its CUDA graph;
        # stage_timer wraps each named stage of step() (csd profile installs a synchronising clock).
        self.use_graph = True
        self.stage_timer: StageTimer = untimed
        with self.warp_stream():
            self.reset()
            if dev.is_cuda:
                self._capture()

    # ------------------------------------------------------------------------------------------
    # rsl-rl VecEnv

    def get_observations(self) -> TensorDict:
        return self._obs_t[self._parity]

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        with self.warp_stream():
            with self.stage_timer("actions"):
                self._actions_t.copy_(actions)
            for name, stage in self.stages:
                if name == "physics":
                    stage()  # times its own parts
                else:
                    with self.stage_timer(name):
                        stage()
        return self._obs_t[self._parity], self._reward_t, self._done_t, self._extras

    @property
    def stages(self) -> list[tuple[str, Callable[[], None]]]:
        """The step, in order, as named stages with one signature (so a profiler can time each)."""
        return [
            ("physics", self._physics),
            ("state", self._pack_state),
            ("rewards", self._rewards),
            ("terminations", self._terminations),
            ("log", self._log),
            ("reset", self._reset_done),
            ("obs", self._pack_observations),
        ]

    # ------------------------------------------------------------------------------------------
    # The skill env contract

    @classmethod
    def from_config(cls, cfg: TrainConfig, skill_dim: int, device: str, settings: dict[str, Any]) -> AnymalEnv:
        if settings:
            raise ValueError(f"the {cls.kind} env takes its settings from the run's config, not {sorted(settings)}")
        return cls(cfg.env, skill_dim=skill_dim, device=device, seed=cfg.seed)

    @classmethod
    def policy_dt(cls, cfg: TrainConfig, settings: dict[str, Any]) -> float:
        return cfg.env.control.dt

    def settings(self) -> dict:
        """Nothing beyond the run's config: its ``EnvConfig`` describes this env whole."""
        return {}

    def set_skill_hook(self, fn: SkillHook) -> None:
        """Install the hook that draws skills for reset worlds; it draws for every world now."""
        self._skill_hook = fn
        fn(torch.ones(self.num_envs, dtype=torch.bool, device=self.device), self._skill_t)
        with self.warp_stream():
            self._pack_observations()

    def warp_stream(self) -> contextlib.AbstractContextManager:
        """The block in which warp work runs on the env's stream (torch's current one on CUDA), as the step's does."""
        return wp.ScopedStream(self._stream) if self._stream is not None else contextlib.nullcontext()

    @property
    def _skill_t(self) -> torch.Tensor:
        """(num_envs, skill_dim) the skills of the current observation set."""
        return self._skills_t[self._parity]

    def reset(self) -> TensorDict:
        """Reset every world (spawn pose, nominal joints, zeroed episode buffers), redraw skills and
        return the observations."""
        with self.warp_stream():
            self.d.reset_mask.fill_(True)
            self._reset_masked()
            self._pack_observations()
        return self.get_observations()

    def rewind(self, draw: int) -> None:
        """Set every reset counter, which picks the spawn draw, to ``draw`` and reset every world."""
        with self.warp_stream():
            self.d.reset_count.fill_(draw)
        self.reset()

    def state_dict(self) -> dict[str, torch.Tensor]:
        """Everything the next step reads, so that a resumed run continues its episodes exactly: the
        scene's physics state, the episode buffers (counters, previous actions, air times, the reset
        streams' counters), this step's contacts and the skills (copies)."""
        t = wp.to_torch
        out = {f"scene.{k}": v for k, v in self.scene.state_dict().items()}
        out |= {name: t(getattr(self.d, name)).clone() for name in _CARRIED}
        return out | {"skill": self._skill_t.clone()}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Restore :meth:`state_dict` of an env with the same config, in place, and repack the observations."""
        ours = self.state_dict()
        if set(state) != set(ours):
            raise ValueError(f"AnymalEnv state has entries {sorted(state)}, this env {sorted(ours)}")
        for name, value in state.items():
            if value.shape != ours[name].shape:
                raise ValueError(f"AnymalEnv state {name!r} has shape {tuple(value.shape)}, this env {tuple(ours[name].shape)}")
        with self.warp_stream():
            self.scene.load_state_dict({k.removeprefix("scene."): v for k, v in state.items() if k.startswith("scene.")})
            for name in _CARRIED:
                wp.to_torch(getattr(self.d, name)).copy_(state[name])
            self._skill_t.copy_(state["skill"])
            self._pack_observations()

    # ------------------------------------------------------------------------------------------
    # Stages

    def _physics(self) -> None:
        if self._graph is not None and self.use_graph:
            with self.stage_timer("physics"):
                wp.capture_launch(self._graph)
        else:
            self.simulate()

    def simulate(self) -> None:
        """Action → PD target, ``substeps`` × (PD torques, solver substep), contact update."""
        timer = self.stage_timer
        with timer("pd"):
            self.apply_actions()
        for _ in range(self.cfg.control.substeps):
            with timer("pd"):
                self.substep_pd()
            with timer("solver"):
                self.substep_solver()
        with timer("contacts"):
            self.scene.update_contacts()

    def apply_actions(self) -> None:
        pd.action_to_target(self.m, self.d)

    def substep_pd(self) -> None:
        pd.pd_torques(self.m, self.d)

    def substep_solver(self) -> None:
        self.scene.step(self.cfg.control.sim_dt)

    def _capture(self) -> None:
        # Warm up outside the capture so lazily allocated solver buffers exist before recording. The
        # reset after it must not count as a reset: the counters pick the spawn draws, and a seed has to
        # spawn the same worlds on the CPU, which does not warm up.
        self.simulate()
        self.rewind(0)
        self._graph = self.capture_graph(self.simulate)

    def capture_graph(self, fn: Callable[[], None]) -> wp.Graph:
        """``fn``'s warp work recorded as a CUDA graph, to replay with ``wp.capture_launch`` inside
        :meth:`warp_stream` (CUDA only; warm ``fn`` up first).

        The capture runs on a stream of its own because torch's current stream is, by default, the legacy
        default stream, on which CUDA cannot capture; a graph captured anywhere replays on any stream.
        That stream is also made the device's current one for the capture: ``wp.ScopedCapture(stream=...)``
        only records that stream, while ``wp.launch`` (here and inside the solver) launches on the current
        one.
        """
        capture_stream = wp.Stream(self._wp_device)
        capture_stream.wait_stream(self._stream)
        with (
            wp.ScopedStream(capture_stream, sync_enter=False),
            wp.ScopedCapture(device=self._wp_device, stream=capture_stream) as capture,
        ):
            fn()
        self._stream.wait_stream(capture_stream)
        return capture.graph

    def _pack_state(self) -> None:
        obs_k.pack_state(self.m, self.d)

    def _rewards(self) -> None:
        rewards.compute_rewards(self.m, self.d)

    def _terminations(self) -> None:
        terminations.compute_terminations(self.m, self.d)

    def _log(self) -> None:
        # Means over the worlds whose episode ended at this step. A step where none ended reports
        # 0, which biases these curves towards 0 only when fewer than about one world ends per step.
        # Written in place into one buffer that extras["log"] holds views of (bound once): per entry,
        # per step arithmetic would be a few kernel launches each.
        done, buf, n = self._done_t, self._log_buf, len(self.reward_terms)
        count = done.sum().clamp_(min=1.0)
        dist = torch.linalg.norm(self._base_xy_t - self._spawn_xy_t, dim=1).mul_(done)
        torch.mv(self._episode_sums_t.T, done, out=buf[:n])
        torch.sum(dist, 0, out=buf[n])
        # The counter still holds the ended episodes' lengths [policy steps]: the reset comes after the log.
        torch.dot(self.episode_length_buf.float(), done, out=buf[n + 1])
        # A fall: an episode that ended before its time out (a termination).
        torch.dot(1.0 - self._time_out_t.float(), done, out=buf[n + 2])
        buf[: n + 3].div_(count)
        torch.amax(dist, 0, out=buf[n + 3])
        # Worlds whose contact or constraint buffers overflowed since construction (sized from the model).
        torch.sum(self._overflow_bits_t != 0, 0, dtype=torch.float32, out=buf[n + 4])

    def _reset_done(self) -> None:
        previous, self._parity = self._parity, self._parity ^ 1
        wp.copy(self._obs[self._parity].skill, self._obs[previous].skill)
        self._reset_masked()

    def _reset_masked(self) -> None:
        reset.reset_worlds(self.m, self.d)
        self.scene.reset_worlds(self.d.reset_mask)
        if self._skill_hook is not None:
            self._skill_hook(self._reset_mask_t, self._skill_t)

    def _pack_observations(self) -> None:
        obs_k.pack_observations(self.m, self.d, self._obs[self._parity])
