"""Profiling training: full iterations as ``SkillRunner.learn`` runs them, split by stage, and the kernels
of one update."""

from __future__ import annotations

import contextlib
import io
import time
from collections.abc import Callable, Iterator
from typing import Any

from csd.config import TrainConfig
from tools.profile.report import TrainProfile
from tools.profile.timing import SolverIterations, StageClock, clocked, peak_bytes_per_world, reset_peak_memory, sync


def _update_kernels(runner, learn_one: Callable[[], object], device: str, top: int) -> tuple[list[dict], float]:
    """Torch's profiler around the runner's ``update_other`` stage (``alg.update``) during ``learn_one()``
    (one iteration): the ``top`` kernels by device time on CUDA (by self CPU time of its operators
    elsewhere) as ``{"name", "ms_per_iteration", "calls_per_iteration"}``, and the sum over all of them in ms."""
    from torch.autograd import DeviceType
    from torch.profiler import ProfilerActivity, profile

    cuda = device.startswith("cuda")
    prof = profile(activities=[ProfilerActivity.CUDA if cuda else ProfilerActivity.CPU])

    @contextlib.contextmanager
    def profiled(name: str) -> Iterator[None]:
        if name != "update_other":
            yield
            return
        with prof:
            yield
            sync(device)

    with clocked(profiled, runner, graphed=True):
        learn_one()
    rows = [
        {"name": e.key, "ms_per_iteration": (e.self_device_time_total if cuda else e.self_cpu_time_total) / 1e3,
         "calls_per_iteration": e.count}
        for e in prof.key_averages() if not cuda or e.device_type == DeviceType.CUDA
    ]
    rows.sort(key=lambda r: -r["ms_per_iteration"])
    return rows[:top], sum(r["ms_per_iteration"] for r in rows)


RunnerFactory = Callable[[TrainConfig, str], Any]
"""``build_runner(cfg, device)``: a training runner (:class:`train.skill_runner.SkillRunner`) on a new env of
``cfg`` on ``device``, as a training run builds them, writing nothing (``csd profile`` passes
:func:`train.profiling.build_runner`: tools/ cannot import train/)."""


def profile_train(cfg: TrainConfig, device: str, iterations: int, build_runner: RunnerFactory, warmup: int = 2,
                  top: int = 15) -> TrainProfile:
    """Profile training ``cfg.env.num_envs`` worlds with ``cfg``'s method on ``device`` over ``iterations``
    iterations (after ``warmup`` iterations), then split ``iterations`` more iterations by stage."""
    if iterations <= 0:
        raise ValueError(f"iterations must be > 0, got {iterations}")
    cuda = device.startswith("cuda")
    if cuda:
        reset_peak_memory(device)
    runner = build_runner(cfg, device)  # rsl-rl's print of the networks stays in runner.networks
    env, alg, steps = runner.env, runner.alg, cfg.ppo.num_steps_per_env

    def learn(n: int) -> float:
        with contextlib.redirect_stderr(io.StringIO()):  # the runner's progress bar
            sync(device)
            t0 = time.perf_counter()
            runner.learn(n)
            sync(device)
        return (time.perf_counter() - t0) / n

    learn(warmup)
    phases = dict(runner.phase_seconds)
    iteration_s = learn(iterations)
    phases_ms = {k: 1e3 * (runner.phase_seconds[k] - phases[k]) / iterations for k in phases}

    iterations_seen = SolverIterations(env.scene)  # each step's last substep (CUDA), or every substep
    clock = StageClock(device, iterations, probes={"physics": iterations_seen, "solver": iterations_seen})
    with clocked(clock, env, runner, alg, graphed=True):
        total_s = learn(iterations)
    kernels, kernel_ms = _update_kernels(runner, lambda: learn(1), device, top)
    return TrainProfile(
        method=cfg.objective.method,
        fast_update=alg.fast_update,
        update_path=alg.update_path,
        steps_per_iteration=steps,
        iterations=iterations,
        train_steps_per_s=env.num_envs * steps / iteration_s,
        total_ms_per_iteration=1e3 * total_s,
        stages_ms_per_iteration=dict(clock.ms),
        peak_mem_bytes_per_world=peak_bytes_per_world(device, env.num_envs) if cuda else None,
        solver_iterations=iterations_seen.mean,
        phases_ms_per_iteration=phases_ms,
        update_kernels=kernels,
        update_kernel_ms=kernel_ms,
    )

