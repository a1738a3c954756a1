"""The vectorized ANYmal-C environment: an rsl-rl ``VecEnv`` over N Newton worlds.

This is the one module where warp meets torch. Every buffer is a warp array allocated once; the
torch tensors handed to rsl-rl are zero-copy views of them, bound once. One policy step:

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

import torch
import warp as wp
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from csd.checks import check_device
from csd.config import EnvConfig
from csd.scene import Scene
from csd.skills import SkillHook
from csd.timing import StageTimer, untimed
from kernels import observations as obs_k
from kernels import pd, reset, rewards, terminations

class AnymalEnv(VecEnv):
    """N ANYmal-C worlds on flat ground, stepped at 50 Hz with a 400 Hz PD loop.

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
    position_field = "base_pos"
    heading_field = "base_quat"

    def __init__(self, cfg: EnvConfig, skill_dim: int = 2, device: str = "cpu", seed: int = 0) -> None:
        self.cfg = cfg
        self.device = check_device(device)
        self.num_envs = cfg.num_envs
        self.num_actions = 12
        self.max_episode_length = cfg.episode_length
        self.skill_dim = skill_dim
        self.dt = cfg.control.dt
        self.reward_terms = rewards.TERMS
        self.state_slices = obs_k.slices(obs_k.STATE_FIELDS)
        self._seed = seed
        self._skill_hook: SkillHook | None = None
        self._parity = 0
        dev = self._wp_device = wp.get_device(device)

        self.scene = s = Scene(cfg.scene, world_count=cfg.num_envs, device=device, armature=cfg.control.armature)
        if abs(s.physics_dt - cfg.control.sim_dt) > 1e-9:
            raise ValueError(
                f"ControlConfig.sim_dt: {cfg.control.sim_dt} s differs from the scene's physics step "
                f"{s.physics_dt} s ({s.usd_path})"
            )
        W, d = self.num_envs, skill_dim
        robot = s.robot
        self._joint_vel_limit = min(robot.joint(n).velocity for n in robot.joint_order)
        self._base_com = wp.vec3(*s.model.body_com.numpy()[s.base_body].tolist())

        def zeros(shape, dtype=wp.float32):
            return wp.zeros(shape, dtype=dtype, device=dev)

        # Shapes and units of every buffer are documented in the kernels that write them.
        self._actions = zeros((W, 12))
        self._prev_actions = zeros((W, 12))
        self._q_target = zeros((W, 12))
        self._tau = zeros((W, 12))
        self._prev_joint_vel = zeros((W, 12))
        self._feet_air_time = zeros((W, 4))
        self._projected_gravity = zeros((W, 3))
        self._base_lin_vel = zeros((W, 3))
        self._base_ang_vel = zeros((W, 3))
        self._terms = zeros((W, rewards.NUM_TERMS))
        self._reward = zeros(W)
        self._episode_sums = zeros((W, rewards.NUM_TERMS))
        self._episode_length = zeros(W, wp.int32)
        self._done = zeros(W)
        self._time_out = zeros(W)
        self._reset_mask = zeros(W, wp.bool)
        self._nonfinite_count = zeros(1, wp.int32)
        self._reset_count = zeros(W, wp.int32)
        self._origin_xy = zeros((W, 2))
        self._spawn_xy = zeros((W, 2))
        # One skill buffer per observation set: a reset's new skill must not reach the TensorDict
        # rsl-rl still holds for the step that ended the episode.
        self._skills = [zeros((W, d)) for _ in range(2)]
        self._next_state = zeros((W, obs_k.STATE_DIM))
        self._obs = [
            {
                "policy": zeros((W, obs_k.POLICY_DIM + d)),
                "critic": zeros((W, obs_k.CRITIC_DIM + d)),
                "state": zeros((W, obs_k.STATE_DIM)),
            }
            for _ in range(2)
        ]
        self._q_nom = wp.array(robot.nominal_q, dtype=wp.float32, device=dev)
        self._weights = wp.array(
            rewards.weight_vector(cfg.reward_terms, cfg.reward_weights, self.dt), dtype=wp.float32, device=dev
        )

        # Torch views, bound once.
        t = wp.to_torch
        self._actions_t = t(self._actions)
        self._reward_t = t(self._reward)
        self._done_t = t(self._done)
        self._time_out_t = t(self._time_out)
        self._reset_mask_t = t(self._reset_mask)
        self._episode_sums_t = t(self._episode_sums)
        self._terms_t = t(self._terms)
        self._skills_t = [t(z) for z in self._skills]
        self._next_state_t = t(self._next_state)
        self._spawn_xy_t = t(self._spawn_xy)
        self.episode_length_buf = t(self._episode_length)
        self._overflow_bits_t = t(s.overflow_bits)
        self._obs_t = [
            TensorDict({k: t(v) for k, v in bufs.items()} | {"skill": z}, batch_size=[W], device=device)
            for bufs, z in zip(self._obs, self._skills_t, strict=True)
        ]
        self._base_xy_t = self._next_state_t[:, self.state_slices["base_pos"]][:, :2]
        # extras["log"] (see _log): per reward term, the distance mean, the length and the fall fraction
        # (means over the ended worlds), then the distance max and overflows.
        log_keys = [f"/episode_reward/{name}" for name in self.reward_terms]
        log_keys += ["/episode/distance_mean", "/episode/length_mean", "/episode/fall_fraction",
                     "/episode/distance_max", "/solver/overflow_worlds_max"]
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
        with self._on_stream():
            self.reset_all()
            if dev.is_cuda:
                self._capture()

    # ------------------------------------------------------------------------------------------
    # rsl-rl VecEnv

    def get_observations(self) -> TensorDict:
        return self._obs_t[self._parity]

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        with self._on_stream():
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

    def settings(self) -> dict:
        """Nothing beyond the run's config: its ``EnvConfig`` describes this env whole."""
        return {}

    def set_skill_sampler(self, fn: SkillHook) -> None:
        """Install the hook that draws skills for reset worlds; it draws for every world now."""
        self._skill_hook = fn
        fn(torch.ones(self.num_envs, dtype=torch.bool, device=self.device), self._skill_t)
        with self._on_stream():
            self._pack_observations()

    def _on_stream(self) -> contextlib.AbstractContextManager:
        return wp.ScopedStream(self._stream) if self._stream is not None else contextlib.nullcontext()

    @property
    def _skill_t(self) -> torch.Tensor:
        """(num_envs, skill_dim) the skills of the current observation set."""
        return self._skills_t[self._parity]

    @property
    def nonfinite_resets(self) -> torch.Tensor:
        """Worlds reset because their state was not finite, since construction (device scalar)."""
        return wp.to_torch(self._nonfinite_count)[0]

    @property
    def reward_terms_t(self) -> torch.Tensor:
        """(num_envs, len(TERMS)) this step's weighted reward terms, one column per term."""
        return self._terms_t

    def reset_all(self) -> None:
        """Reset every world (spawn pose, nominal joints, zeroed episode buffers) and redraw skills."""
        self._reset_mask.fill_(True)
        self._reset_masked()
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
        pd.action_to_target(self._actions, self._q_nom, self.cfg.control.action_scale, self._q_target)

    def substep_pd(self) -> None:
        c, s = self.cfg.control, self.scene
        pd.pd_torques(
            s.joint_q_2d, s.joint_qd_2d, self._q_target, s.joint_q_index, s.joint_qd_index,
            c.kp, c.kd, c.effort_limit, s.joint_f_2d, self._tau,
        )

    def substep_solver(self) -> None:
        self.scene.step(self.cfg.control.sim_dt)

    def _capture(self) -> None:
        # Warm up outside the capture so lazily allocated solver buffers exist before recording. The
        # reset after it must not count as a reset: the counters pick the spawn draws, and a seed has to
        # spawn the same worlds on the CPU, which does not warm up.
        self.simulate()
        self._reset_count.zero_()
        self.reset_all()
        self._graph = self.capture_graph(self.simulate)

    def capture_graph(self, fn: Callable[[], None]) -> wp.Graph:
        """``fn``'s warp work recorded as a CUDA graph, to replay with ``wp.capture_launch`` inside
        :meth:`_on_stream` (CUDA only; warm ``fn`` up first).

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
        s = self.scene
        obs_k.pack_state(
            s.joint_q_2d, s.joint_qd_2d, s.joint_q_index, s.joint_qd_index, self._q_nom, self._base_com,
            self._origin_xy, self._next_state, self._projected_gravity,
        )

    def _rewards(self) -> None:
        s, cfg = self.scene, self.cfg
        rewards.compute_rewards(
            s.joint_q_2d, s.joint_qd_2d, s.joint_q_index, s.joint_qd_index, self._q_nom, self._actions, self._tau,
            self._projected_gravity, s.contact_force, self._weights, cfg.contact_threshold, self.dt,
            cfg.base_height_target, self._joint_vel_limit, cfg.air_time_target, self._feet_air_time,
            self._prev_actions, self._prev_joint_vel, self._episode_sums, self._terms, self._reward,
        )

    def _terminations(self) -> None:
        s, cfg = self.scene, self.cfg
        terminations.compute_terminations(
            s.joint_q_2d, s.joint_qd_2d, s.contact_force, cfg.contact_threshold, self.max_episode_length,
            cfg.terminate_on_base_contact, self._episode_length, self._nonfinite_count, self._done,
            self._time_out, self._reset_mask,
        )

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
        wp.copy(self._skills[self._parity], self._skills[previous])
        self._reset_masked()

    def _reset_masked(self) -> None:
        s, cfg = self.scene, self.cfg
        reset.reset_worlds(
            self._reset_mask, s.joint_q_index, self._q_nom, self._origin_xy, self._seed, cfg.spawn_height,
            cfg.spawn_xy_range, cfg.spawn_yaw_range, cfg.joint_noise, self._reset_count, s.joint_q_2d,
            s.joint_qd_2d, self._episode_length, self._actions, self._prev_actions, self._prev_joint_vel,
            self._feet_air_time, self._episode_sums, self._spawn_xy,
        )
        s.reset_worlds(self._reset_mask)
        if self._skill_hook is not None:
            self._skill_hook(self._reset_mask_t, self._skill_t)

    def _pack_observations(self) -> None:
        s, bufs = self.scene, self._obs[self._parity]
        obs_k.pack_observations(
            s.joint_q_2d, s.joint_qd_2d, s.joint_q_index, s.joint_qd_index, self._q_nom, self._base_com,
            self._actions, s.contact_force, self.cfg.contact_threshold, self._origin_xy, self._skills[self._parity],
            bufs["policy"], bufs["critic"], bufs["state"], self._projected_gravity, self._base_lin_vel,
            self._base_ang_vel,
        )
