"""Throughput and per-stage profile of the env, against raw Newton stepping of the same scene.

Everything is measured in one run, on one device, after a warm-up that absorbs kernel compilation
and graph capture:

* ``raw``: the same ``Scene`` with the same substeps, only the solver in one CUDA graph (the ceiling:
  no PD, rewards, observations or resets; the joint torques stay those of the first PD substep).
* ``env``: ``AnymalEnv.step`` as training calls it (physics graph + post-physics kernels).
* per stage: one step run stage by stage, ungraphed, with a device synchronisation between stages
  (pd, solver and contacts split out of physics); times are per 50 Hz step.
* per kernel (CUDA only): Warp's CUDA activity timing over the ungraphed steps, top kernels by time.

Used by ``csd profile``; ``python -m tools.profile --help`` runs it directly.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import torch
import warp as wp

from csd.config import EnvConfig


def _sync(device: str) -> None:
    wp.synchronize_device(device)
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


def _time(fn: Callable[[], None], steps: int, device: str) -> float:
    """Seconds per call of ``fn`` over ``steps`` calls."""
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    _sync(device)
    return (time.perf_counter() - t0) / steps


@dataclass
class Profile:
    num_envs: int
    device: str
    raw_steps_per_s: float
    env_steps_per_s: float
    total_ms: float
    stages_ms: dict[str, float]
    kernels: list[dict]
    peak_mem_bytes_per_world: float | None

    def to_dict(self) -> dict:
        total = self.total_ms
        return {
            "num_envs": self.num_envs,
            "device": self.device,
            "raw_env_steps_per_s": self.raw_steps_per_s,
            "env_steps_per_s": self.env_steps_per_s,
            "env_over_raw": self.env_steps_per_s / self.raw_steps_per_s,
            "total_ms_per_step": total,
            "stages": {
                name: {
                    "ms_per_step": ms,
                    "us_per_step_per_world": 1e3 * ms / self.num_envs,
                    "share": ms / total if total > 0 else 0.0,
                }
                for name, ms in self.stages_ms.items()
            },
            "top_kernels": self.kernels,
            "peak_mem_bytes_per_world": self.peak_mem_bytes_per_world,
        }


def profile_env(cfg: EnvConfig, device: str, steps: int, warmup: int = 3, top: int = 15) -> Profile:
    """Profile ``cfg.num_envs`` worlds of the env on ``device`` over ``steps`` policy steps."""
    from csd.env import AnymalEnv

    if steps <= 0:
        raise ValueError(f"steps must be > 0, got {steps}")
    cuda = device.startswith("cuda")
    if cuda:
        torch.cuda.reset_peak_memory_stats(device)
    env = AnymalEnv(cfg, skill_dim=2, device=device)
    actions = torch.zeros(env.num_envs, env.num_actions, device=device)
    stream_ctx = env._on_stream

    def env_step() -> None:
        env.step(actions)

    for _ in range(warmup):
        env_step()
    env_s = _time(env_step, steps, device)

    # Raw stepping: only the solver, captured alone, on the same scene.
    scene, c = env.scene, cfg.control

    def raw_substeps() -> None:
        for _ in range(c.substeps):
            scene.step(c.sim_dt)

    with stream_ctx():
        raw_substeps()
        raw_graph = None
        if cuda:
            with wp.ScopedCapture(device=device, stream=env._stream) as cap:
                raw_substeps()
            raw_graph = cap.graph

    def raw_step() -> None:
        with stream_ctx():
            if raw_graph is not None:
                wp.capture_launch(raw_graph)
            else:
                raw_substeps()

    for _ in range(warmup):
        raw_step()
    raw_s = _time(raw_step, steps, device)
    env.reset_all()

    # Stage split, ungraphed, synchronised between stages.
    stage_ms: dict[str, float] = defaultdict(float)
    kernel_s: dict[str, float] = defaultdict(float)
    kernel_n: dict[str, int] = defaultdict(int)

    def timed(name: str, fn: Callable[[], object]) -> None:
        _sync(device)
        t0 = time.perf_counter()
        fn()
        _sync(device)
        stage_ms[name] += 1e3 * (time.perf_counter() - t0) / steps

    if cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_KERNEL_BUILTIN)
    t_all = time.perf_counter()
    for _ in range(steps):
        with stream_ctx():
            timed("actions", lambda: env._actions_t.copy_(actions))
            for name, fn in env.stages:
                if name != "physics":
                    timed(name, fn)
                    continue
                timed("pd", env.apply_actions)
                for _ in range(c.substeps):
                    timed("pd", env.substep_pd)
                    timed("solver", env.substep_solver)
                timed("contacts", env.scene.update_contacts)
    total_s = (time.perf_counter() - t_all) / steps
    if cuda:
        for r in wp.timing_end():
            kernel_s[r.name] += r.elapsed / 1e3
            kernel_n[r.name] += 1
    kernels = sorted(
        ({"name": k, "ms_per_step": 1e3 * v / steps, "launches_per_step": kernel_n[k] / steps} for k, v in kernel_s.items()),
        key=lambda r: -r["ms_per_step"],
    )[:top]
    peak = None
    if cuda:
        warp_peak = wp.get_mempool_used_mem_high(device) if wp.is_mempool_enabled(device) else 0
        peak = (warp_peak + torch.cuda.max_memory_allocated(device)) / env.num_envs
    return Profile(
        num_envs=env.num_envs,
        device=device,
        raw_steps_per_s=env.num_envs / raw_s,
        env_steps_per_s=env.num_envs / env_s,
        total_ms=1e3 * total_s,
        stages_ms=dict(stage_ms),
        kernels=kernels,
        peak_mem_bytes_per_world=peak,
    )


def format_table(profiles: Sequence[Profile]) -> str:
    lines = [
        f"{'worlds':>8} {'raw steps/s':>14} {'env steps/s':>14} {'env/raw':>8} {'ms/step':>9}",
    ]
    for p in profiles:
        d = p.to_dict()
        lines.append(
            f"{p.num_envs:>8} {p.raw_steps_per_s:>14,.0f} {p.env_steps_per_s:>14,.0f} {d['env_over_raw']:>8.3f} "
            f"{1e3 * p.num_envs / p.env_steps_per_s:>9.3f}"
        )
    for p in profiles:
        d = p.to_dict()
        lines.append(f"\nstages at {p.num_envs} worlds (ungraphed, synchronised; total {p.total_ms:.3f} ms/step)")
        lines.append(f"  {'stage':<14} {'ms/step':>9} {'µs/step/world':>14} {'share':>7}")
        for name, s in d["stages"].items():
            lines.append(f"  {name:<14} {s['ms_per_step']:>9.3f} {s['us_per_step_per_world']:>14.3f} {100 * s['share']:>6.1f}%")
        if p.kernels:
            lines.append(f"  top kernels at {p.num_envs} worlds:")
            for k in p.kernels:
                lines.append(f"    {k['ms_per_step']:8.3f} ms  ×{k['launches_per_step']:<5.0f} {k['name']}")
        if p.peak_mem_bytes_per_world is not None:
            lines.append(f"  peak device memory: {p.peak_mem_bytes_per_world / 1024:.1f} KiB per world")
    return "\n".join(lines)


def run(num_envs: Sequence[int], steps: int, device: str, fmt: str = "table", out: str | None = None,
        cfg: EnvConfig | None = None) -> list[Profile]:
    base = cfg or EnvConfig()
    profiles = [profile_env(replace(base, num_envs=n), device, steps) for n in num_envs]
    text = json.dumps([p.to_dict() for p in profiles], indent=2) if fmt == "json" else format_table(profiles)
    if out:
        with open(out, "w") as f:
            f.write(text + "\n")
    print(text)
    return profiles


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096, 16384])
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--device", default="cuda:0" if torch.cuda.is_available() else "cpu")
    p.add_argument("--format", choices=("table", "json"), default="table")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    run(a.num_envs, a.steps, a.device, a.format, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
