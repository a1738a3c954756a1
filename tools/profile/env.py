"""Profiling the env: ``AnymalEnv.step`` against raw Newton stepping of the same scene, split by stage and
by Warp kernel."""

from __future__ import annotations

import time
from collections import defaultdict

import torch
import warp as wp

from csd.config import EnvConfig
from tools.profile.report import Profile
from tools.profile.timing import (SolverIterations, StageClock, clocked, gc_held, peak_bytes_per_world, reset_peak_memory,
                                  sync, time_calls)


def profile_env(cfg: EnvConfig, device: str, steps: int, warmup: int = 3, top: int = 15) -> Profile:
    """Profile ``cfg.num_envs`` worlds of the env on ``device`` over ``steps`` policy steps."""
    from csd.env.anymal import AnymalEnv

    if steps <= 0:
        raise ValueError(f"steps must be > 0, got {steps}")
    cuda = device.startswith("cuda")
    if cuda:
        reset_peak_memory(device)
    env = AnymalEnv(cfg, skill_dim=2, device=device)
    actions = torch.zeros(env.num_envs, env.num_actions, device=device)
    stream_ctx = env.warp_stream

    def env_step() -> None:
        env.step(actions)

    for _ in range(warmup):
        env_step()
    env_s = time_calls(env_step, steps, device)

    # Raw stepping: only the solver, captured alone, on the same scene.
    scene, c = env.scene, cfg.control

    def raw_substeps() -> None:
        for _ in range(c.substeps):
            scene.step(c.sim_dt)

    with stream_ctx():
        raw_substeps()
        raw_graph = None
        if cuda:
            raw_graph = env.capture_graph(raw_substeps)

    def raw_step() -> None:
        with stream_ctx():
            if raw_graph is not None:
                wp.capture_launch(raw_graph)
            else:
                raw_substeps()

    for _ in range(warmup):
        raw_step()
    raw_s = time_calls(raw_step, steps, device)
    env.reset()

    # Stage split, ungraphed, synchronised between stages.
    iterations_seen = SolverIterations(env.scene)  # of every substep
    clock = StageClock(device, steps, probes={"solver": iterations_seen})
    kernel_s: dict[str, float] = defaultdict(float)
    kernel_n: dict[str, int] = defaultdict(int)
    if cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_KERNEL_BUILTIN)
    with clocked(clock, env), gc_held():
        sync(device)
        t_all = time.perf_counter()
        for _ in range(steps):
            env.step(actions)
        sync(device)
        total_s = (time.perf_counter() - t_all) / steps
    if cuda:
        for r in wp.timing_end():
            kernel_s[r.name] += r.elapsed / 1e3
            kernel_n[r.name] += 1
    kernels = sorted(
        ({"name": k, "ms_per_step": 1e3 * v / steps, "launches_per_step": kernel_n[k] / steps} for k, v in kernel_s.items()),
        key=lambda r: -r["ms_per_step"],
    )[:top]
    peak = peak_bytes_per_world(device, env.num_envs) if cuda else None
    return Profile(
        num_envs=env.num_envs,
        device=device,
        raw_steps_per_s=env.num_envs / raw_s,
        env_steps_per_s=env.num_envs / env_s,
        total_ms=1e3 * total_s,
        stages_ms=dict(clock.ms),
        kernels=kernels,
        peak_mem_bytes_per_world=peak,
        solver_iterations=iterations_seen.mean,
    )

