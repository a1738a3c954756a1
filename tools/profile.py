"""Throughput and per-stage profile of the env, against raw Newton stepping of the same scene.

Everything is measured in one run, on one device, after a warm-up that absorbs kernel compilation
and graph capture:

* ``raw``: the same ``Scene`` with the same substeps, only the solver in one CUDA graph (the ceiling:
  no PD, rewards, observations or resets; the joint torques stay those of the first PD substep).
* ``env``: ``AnymalEnv.step`` as training calls it (physics graph + post-physics kernels).
* per stage: one step run stage by stage, ungraphed, with a device synchronisation between stages
  (pd, solver and contacts split out of physics); times are per 50 Hz step.
* per kernel (CUDA only): Warp's CUDA activity timing over the ungraphed steps, top kernels by time.

With a skill-discovery method (``--method ours|lsd|metra|ase|cassi|dominic``) it also profiles training on the same
worlds, with a :class:`train.runner.SkillRunner` (``train``):

* the full iteration (collect ``num_steps_per_env`` steps, returns, PPO update, encoder update), as
  ``SkillRunner.learn`` runs it, after warm-up iterations (graph captures), and its two phases by the
  runner's own clock (``collection_ms_per_iteration``, ``learning_ms_per_iteration``): unsynchronised,
  so what the host's launches hide behind the device's work stays hidden, as in training;
* per stage: the runner's loop body run stage by stage with a device synchronisation between stages,
  everything as it runs in training: on CUDA the env's physics graph is one ``physics`` stage (launched
  kernel by kernel its solver is about 13 × slower at 4096 worlds, which would swamp the split; the env
  split above has its parts), the learning stages graphed where they are.
  ``encoder_reward`` is the rollout's intrinsic reward inside ``compute_returns`` (``returns`` the rest
  of it), ``storage`` is ``process_env_step``; ``update_other`` is what ``update`` does outside the PPO
  and encoder updates (checks, the final read-back). Times are per iteration and per 50 Hz step.

* per kernel of the update: torch's profiler over one more iteration's ``update`` (the PPO and encoder
  updates and what surrounds them), top kernels by device time on CUDA, those the mini-batch graphs
  replay included (``update_kernels``; on the CPU, operators by self CPU time), with the sum over every
  kernel (``update_kernel_ms``): where it exceeds ``learning_ms_per_iteration``, kernels of the two
  updates ran at the same time.

``solver_iterations`` (env and training): the most iterations any world's constraint solve took, mean
over the solves seen in the stage split (the env's: every substep of the standing robots raw stepping
also holds; training's: each step's last substep). On CUDA the solve iterates until every world has
converged, so this, not the mean over worlds, is what the solver's time follows.

Used by ``csd profile``; ``python -m tools.profile --help`` runs it directly.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import io
import json
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import torch
import warp as wp
from tqdm import tqdm

from csd.config import METHODS, EnvConfig, TrainConfig, check_device, report_cpu_defaults, writable_folder

NUM_ENVS = {"cuda": (1024, 4096, 16384), "cpu": (16, 64)}
"""Default ``--num-envs`` by device type."""


def _sync(device: str) -> None:
    wp.synchronize_device(device)
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


@contextlib.contextmanager
def _gc_held() -> Iterator[None]:
    """Python's cyclic garbage collector held off for the block, as ``timeit`` does: a collection lands
    in whichever step it falls in, and over the few steps of a CPU profile one can put tens of ms
    inside a step but outside every stage of its split."""
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def _time(fn: Callable[[], None], steps: int, device: str) -> float:
    """Seconds per call of ``fn`` over ``steps`` calls."""
    with _gc_held():
        _sync(device)
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        _sync(device)
    return (time.perf_counter() - t0) / steps


class _StageClock:
    """Synchronised wall time of named, possibly nested stages; a stage's time excludes its sub-stages."""

    def __init__(self, device: str, divisor: int, probes: dict[str, Callable[[], None]] | None = None) -> None:
        self.device = device
        self.divisor = divisor
        self.ms: dict[str, float] = defaultdict(float)
        self._children: list[float] = []
        # Called after the named stage, outside its time (the stage must not be nested in another).
        self.probes = probes or {}

    @contextlib.contextmanager
    def __call__(self, name: str) -> Iterator[None]:
        _sync(self.device)
        self._children.append(0.0)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            _sync(self.device)
            elapsed = time.perf_counter() - t0
            inner = self._children.pop()
            self.ms[name] += 1e3 * (elapsed - inner) / self.divisor
            if self._children:
                self._children[-1] += elapsed
            if name in self.probes:
                self.probes[name]()


class _SolverIterations:
    """The most iterations any world's solve took, per probed solve (a host read: stage split only)."""

    def __init__(self, scene) -> None:
        self.scene = scene
        self.maxima: list[int] = []

    def __call__(self) -> None:
        self.maxima.append(int(wp.to_torch(self.scene.solver_iterations).max()))

    @property
    def mean(self) -> float:
        return sum(self.maxima) / len(self.maxima)


def _stage_table(stages_ms: dict[str, float], total_ms: float, num_envs: int, steps_per_unit: int = 1) -> dict:
    """Per stage: ms per step, µs per step per world, share of ``total_ms`` (stage times are per unit of
    ``steps_per_unit`` policy steps: 1 for the env, ``num_steps_per_env`` for a training iteration)."""
    out = {}
    for name, ms in stages_ms.items():
        row = {
            "ms_per_step": ms / steps_per_unit,
            "us_per_step_per_world": 1e3 * ms / steps_per_unit / num_envs,
            "share": ms / total_ms if total_ms > 0 else 0.0,
        }
        if steps_per_unit != 1:
            row = {"ms_per_iteration": ms} | row
        out[name] = row
    return out


@dataclass
class TrainProfile:
    method: str
    fast_update: bool
    update_path: str
    steps_per_iteration: int
    iterations: int
    train_steps_per_s: float
    total_ms_per_iteration: float
    stages_ms_per_iteration: dict[str, float]
    peak_mem_bytes_per_world: float | None
    solver_iterations: float
    # The unsynchronised iterations' collection and learning phases (the runner's own clock), so
    # overlap between the host's launches and the device's work stays in them.
    phases_ms_per_iteration: dict[str, float]
    # Top kernels of one update (name, ms and calls per iteration), and the sum over all its kernels.
    update_kernels: list[dict] = field(default_factory=list)
    update_kernel_ms: float = 0.0

    def to_dict(self, num_envs: int, raw_steps_per_s: float) -> dict:
        total = self.total_ms_per_iteration
        return {
            "method": self.method,
            "fast_update": self.fast_update,
            "update_path": self.update_path,
            "steps_per_iteration": self.steps_per_iteration,
            "iterations": self.iterations,
            "train_env_steps_per_s": self.train_steps_per_s,
            "train_over_raw": self.train_steps_per_s / raw_steps_per_s,
            "ms_per_iteration": 1e3 * num_envs * self.steps_per_iteration / self.train_steps_per_s,
            "total_ms_per_iteration": total,
            "total_ms_per_step": total / self.steps_per_iteration,
            "collection_ms_per_iteration": self.phases_ms_per_iteration["collection"],
            "learning_ms_per_iteration": self.phases_ms_per_iteration["learning"],
            "stages": _stage_table(self.stages_ms_per_iteration, total, num_envs, self.steps_per_iteration),
            "physics_over_raw": self._physics_over_raw(num_envs, raw_steps_per_s),
            "solver_iterations": self.solver_iterations,
            "peak_mem_bytes_per_world": self.peak_mem_bytes_per_world,
            "update_kernels": self.update_kernels,
            "update_kernel_ms": self.update_kernel_ms,
        }

    def _physics_over_raw(self, num_envs: int, raw_steps_per_s: float) -> float | None:
        """The physics graph's time per step in training over raw stepping's (CUDA, where physics is
        one stage): above 1 where moving, falling and resetting robots have more contacts and need more
        solver iterations than the standing ones raw stepping measures. None where physics is split
        into its parts."""
        ms = self.stages_ms_per_iteration.get("physics")
        if ms is None:
            return None
        return ms / self.steps_per_iteration / (1e3 * num_envs / raw_steps_per_s)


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
    solver_iterations: float
    train: TrainProfile | None = None

    def to_dict(self) -> dict:
        total = self.total_ms
        out = {
            "num_envs": self.num_envs,
            "device": self.device,
            "raw_env_steps_per_s": self.raw_steps_per_s,
            "env_steps_per_s": self.env_steps_per_s,
            "env_over_raw": self.env_steps_per_s / self.raw_steps_per_s,
            "total_ms_per_step": total,
            "stages": _stage_table(self.stages_ms, total, self.num_envs),
            "top_kernels": self.kernels,
            "peak_mem_bytes_per_world": self.peak_mem_bytes_per_world,
            "solver_iterations": self.solver_iterations,
        }
        if self.train is not None:
            out["train"] = self.train.to_dict(self.num_envs, self.raw_steps_per_s)
        return out


@contextlib.contextmanager
def _clocked(clock: _StageClock, *parts, graphed: bool = False) -> Iterator[None]:
    """Install ``clock`` as the stage timer of ``parts`` (env, runner, PPO hook); unless ``graphed``, the env
    runs its physics launch by launch meanwhile, so pd, solver and contacts are timed apart. Restores
    both on exit."""
    saved = [(part, part.stage_timer, getattr(part, "use_graph", None)) for part in parts]
    for part in parts:
        part.stage_timer = clock
        if hasattr(part, "use_graph") and not graphed:
            part.use_graph = False
    try:
        yield
    finally:
        for part, timer, graph in saved:
            part.stage_timer = timer
            if graph is not None:
                part.use_graph = graph


def _reset_peak_memory(device: str) -> None:
    # Warp's high-water mark cannot be reset: the previous world count's env and runner must be gone
    # (they may hold reference cycles) so that, over ascending world counts, the mark is this count's.
    gc.collect()
    # torch's memory-stat calls do not initialise CUDA themselves and fail before its first use.
    torch.cuda.init()
    torch.cuda.reset_peak_memory_stats(device)


def _peak_bytes_per_world(device: str, num_envs: int) -> float:
    """Warp's mempool high-water mark (since the process started) plus torch's peak (since its last reset)."""
    warp_peak = wp.get_mempool_used_mem_high(device) if wp.is_mempool_enabled(device) else 0
    return (warp_peak + torch.cuda.max_memory_allocated(device)) / num_envs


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
            _sync(device)

    with _clocked(profiled, runner, graphed=True):
        learn_one()
    rows = [
        {"name": e.key, "ms_per_iteration": (e.self_device_time_total if cuda else e.self_cpu_time_total) / 1e3,
         "calls_per_iteration": e.count}
        for e in prof.key_averages() if not cuda or e.device_type == DeviceType.CUDA
    ]
    rows.sort(key=lambda r: -r["ms_per_iteration"])
    return rows[:top], sum(r["ms_per_iteration"] for r in rows)


def profile_train(cfg: TrainConfig, device: str, iterations: int, warmup: int = 2, top: int = 15) -> TrainProfile:
    """Profile training ``cfg.env.num_envs`` worlds with ``cfg``'s method on ``device`` over ``iterations``
    iterations (after ``warmup`` iterations), then split ``iterations`` more iterations by stage."""
    from csd.envs import build_env
    from csd.objectives import skill_prior
    from csd.skills import SkillSampler
    from train.runner import SkillRunner, variant_env

    if iterations <= 0:
        raise ValueError(f"iterations must be > 0, got {iterations}")
    cuda = device.startswith("cuda")
    if cuda:
        _reset_peak_memory(device)
    cfg = replace(cfg, env=variant_env(cfg.env, cfg.variant), device=device)
    torch.manual_seed(cfg.seed)
    env = build_env(cfg, device)
    sampler = SkillSampler.of(skill_prior(cfg.skill, cfg.objective.method), cfg.seed, env.device)
    env.set_skill_sampler(sampler)
    with contextlib.redirect_stdout(io.StringIO()):  # rsl-rl prints the models; stdout carries the report
        runner = SkillRunner(env, cfg, None, device, sampler)
    alg, steps = runner.alg, cfg.ppo.num_steps_per_env

    def learn(n: int) -> float:
        with contextlib.redirect_stderr(io.StringIO()):  # the runner's progress bar
            _sync(device)
            t0 = time.perf_counter()
            runner.learn(n)
            _sync(device)
        return (time.perf_counter() - t0) / n

    learn(warmup)
    phases = dict(runner.phase_seconds)
    iteration_s = learn(iterations)
    phases_ms = {k: 1e3 * (runner.phase_seconds[k] - phases[k]) / iterations for k in phases}

    iterations_seen = _SolverIterations(env.scene)  # each step's last substep (CUDA), or every substep
    clock = _StageClock(device, iterations, probes={"physics": iterations_seen, "solver": iterations_seen})
    with _clocked(clock, env, runner, alg, graphed=True):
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
        peak_mem_bytes_per_world=_peak_bytes_per_world(device, env.num_envs) if cuda else None,
        solver_iterations=iterations_seen.mean,
        phases_ms_per_iteration=phases_ms,
        update_kernels=kernels,
        update_kernel_ms=kernel_ms,
    )


def profile_env(cfg: EnvConfig, device: str, steps: int, warmup: int = 3, top: int = 15) -> Profile:
    """Profile ``cfg.num_envs`` worlds of the env on ``device`` over ``steps`` policy steps."""
    from csd.env import AnymalEnv

    if steps <= 0:
        raise ValueError(f"steps must be > 0, got {steps}")
    cuda = device.startswith("cuda")
    if cuda:
        _reset_peak_memory(device)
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
            raw_graph = env.capture_graph(raw_substeps)

    def raw_step() -> None:
        with stream_ctx():
            if raw_graph is not None:
                wp.capture_launch(raw_graph)
            else:
                raw_substeps()

    for _ in range(warmup):
        raw_step()
    raw_s = _time(raw_step, steps, device)
    env.reset()

    # Stage split, ungraphed, synchronised between stages.
    iterations_seen = _SolverIterations(env.scene)  # of every substep
    clock = _StageClock(device, steps, probes={"solver": iterations_seen})
    kernel_s: dict[str, float] = defaultdict(float)
    kernel_n: dict[str, int] = defaultdict(int)
    if cuda:
        wp.timing_begin(cuda_filter=wp.TIMING_KERNEL | wp.TIMING_KERNEL_BUILTIN)
    with _clocked(clock, env), _gc_held():
        _sync(device)
        t_all = time.perf_counter()
        for _ in range(steps):
            env.step(actions)
        _sync(device)
        total_s = (time.perf_counter() - t_all) / steps
    if cuda:
        for r in wp.timing_end():
            kernel_s[r.name] += r.elapsed / 1e3
            kernel_n[r.name] += 1
    kernels = sorted(
        ({"name": k, "ms_per_step": 1e3 * v / steps, "launches_per_step": kernel_n[k] / steps} for k, v in kernel_s.items()),
        key=lambda r: -r["ms_per_step"],
    )[:top]
    peak = _peak_bytes_per_world(device, env.num_envs) if cuda else None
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


def _kib(b: float | None) -> str:
    return "-" if b is None else f"{b / 1024:.1f}"


def _sections(profiles: Sequence[Profile]) -> list[tuple[str, list[str], list[list[str]]]]:
    """The report as (title, header, rows) tables: the scaling table, then per world count its env
    stages, top kernels and training stages."""
    train = all(p.train is not None for p in profiles) and bool(profiles)
    head = ["worlds", "raw steps/s", "env steps/s", "env/raw", "ms/step", "solver its"]
    if train:
        head += ["train steps/s", "train/raw", "ms/iter", "collect ms", "learn ms", "physics/raw", "train solver its",
                 "update"]
    head += ["env KiB/world"] + (["train KiB/world"] if train else [])
    dicts = [p.to_dict() for p in profiles]
    scaling = []
    for p, d in zip(profiles, dicts):
        row = [str(p.num_envs), f"{p.raw_steps_per_s:,.0f}", f"{p.env_steps_per_s:,.0f}", f"{d['env_over_raw']:.3f}",
               f"{1e3 * p.num_envs / p.env_steps_per_s:.3f}", f"{p.solver_iterations:.2f}"]
        if train:
            t = d["train"]
            ratio = t["physics_over_raw"]
            row += [f"{t['train_env_steps_per_s']:,.0f}", f"{t['train_over_raw']:.3f}", f"{t['ms_per_iteration']:.2f}",
                    f"{t['collection_ms_per_iteration']:.2f}", f"{t['learning_ms_per_iteration']:.2f}",
                    "-" if ratio is None else f"{ratio:.2f}", f"{t['solver_iterations']:.2f}", t["update_path"]]
        row += [_kib(p.peak_mem_bytes_per_world)] + ([_kib(p.train.peak_mem_bytes_per_world)] if train else [])
        scaling.append(row)
    out = [("scaling (peak device memory per world: CUDA only)", head, scaling)]
    for p, d in zip(profiles, dicts):
        out.append((
            f"stages at {p.num_envs} worlds (ungraphed, synchronised; total {p.total_ms:.3f} ms/step)",
            ["stage", "ms/step", "µs/step/world", "share"],
            [[n, f"{s['ms_per_step']:.3f}", f"{s['us_per_step_per_world']:.3f}", f"{100 * s['share']:.1f}%"]
             for n, s in d["stages"].items()],
        ))
        if p.kernels:
            out.append((
                f"top Warp kernels at {p.num_envs} worlds (ungraphed steps)",
                ["kernel", "ms/step", "launches/step"],
                [[k["name"], f"{k['ms_per_step']:.3f}", f"{k['launches_per_step']:.0f}"] for k in p.kernels],
            ))
        if p.train is not None:
            t = d["train"]
            path = t["update_path"]
            out.append((
                f"training stages at {p.num_envs} worlds ({t['method']}, {path} update, {t['steps_per_iteration']} "
                f"steps per iteration; synchronised; total {t['total_ms_per_iteration']:.2f} ms/iteration)",
                ["stage", "ms/iter", "ms/step", "µs/step/world", "share"],
                [[n, f"{s['ms_per_iteration']:.3f}", f"{s['ms_per_step']:.3f}", f"{s['us_per_step_per_world']:.3f}",
                  f"{100 * s['share']:.1f}%"] for n, s in t["stages"].items()],
            ))
            if p.train.update_kernels:
                what = "kernels by device time" if p.device.startswith("cuda") else "operators by self CPU time"
                out.append((
                    f"top {what} of one update at {p.num_envs} worlds (torch's profiler; "
                    f"{p.train.update_kernel_ms:.2f} ms over all of them)",
                    ["kernel", "ms/iter", "calls/iter"],
                    [[_short(k["name"]), f"{k['ms_per_iteration']:.3f}", str(k["calls_per_iteration"])]
                     for k in p.train.update_kernels],
                ))
    return out


def _short(name: str, width: int = 100) -> str:
    # cuBLAS and torch kernel names are C++ templates hundreds of characters long; the JSON keeps them whole.
    return name if len(name) <= width else name[: width - 1] + "…"


def format_table(profiles: Sequence[Profile], markdown: bool = False) -> str:
    """The report as aligned text or, with ``markdown``, as Markdown tables (as docs/PERFORMANCE.md
    quotes them); the first column is a name, the others are right-aligned numbers."""
    blocks = []
    for title, head, rows in _sections(profiles):
        if markdown:
            lines = [f"**{title}**", "", "| " + " | ".join(head) + " |",
                     "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|"]
            lines += ["| " + " | ".join(r) + " |" for r in rows]
        else:
            widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
            lines = [title] + ["  ".join(v.ljust(w) if i == 0 else v.rjust(w) for i, (v, w) in enumerate(zip(r, widths)))
                               for r in [head, *rows]]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def run(num_envs: Sequence[int], steps: int, device: str, fmt: str = "table", out: str | None = None,
        cfg: EnvConfig | TrainConfig | None = None, method: str | None = None, iterations: int = 3) -> list[Profile]:
    """Profile each world count; with ``method`` (or a :class:`TrainConfig` as ``cfg``) training too.

    ``cfg``: the env settings (an :class:`EnvConfig`) or a whole training config whose env, network
    and update settings are profiled; ``method`` overrides its objective. ``iterations``: training
    iterations measured (and as many split by stage), after two warm-up iterations.
    """
    if method is not None and method not in METHODS:
        raise ValueError(f"--method: unknown method {method!r}; known: {', '.join(METHODS)}")
    # Before any world is built: a bad flag should not cost a scene build to find out.
    check_device(device, "--device")
    for flag, value in (("--steps", steps), ("--iterations", iterations), *(("--num-envs", n) for n in num_envs)):
        if value <= 0:
            raise ValueError(f"{flag}: must be > 0, got {value}")
    if out:
        if Path(out).is_dir():
            raise ValueError(f"--out: {out} is a folder; give a file name")
        writable_folder(Path(out).resolve().parent, "--out")
    train_cfg = cfg if isinstance(cfg, TrainConfig) else None
    if method is not None:
        train_cfg = train_cfg or TrainConfig(env=cfg or EnvConfig())
        train_cfg = replace(train_cfg, objective=replace(train_cfg.objective, method=method))
    base = train_cfg.env if train_cfg is not None else cfg or EnvConfig()
    profiles: list[Profile] = []
    text = ""
    # On stderr, so that a long GPU run shows which world count it is at.
    bar = tqdm(total=len(num_envs) * (1 if train_cfg is None else 2), desc="profile", unit="part", dynamic_ncols=True)
    for n in num_envs:
        bar.set_description(f"{n} worlds: env")
        p = profile_env(replace(base, num_envs=n), device, steps)
        bar.update()
        if train_cfg is not None:
            bar.set_description(f"{n} worlds: training")
            p.train = profile_train(replace(train_cfg, env=replace(base, num_envs=n)), device, iterations)
            bar.update()
        profiles.append(p)
        text = (json.dumps([p.to_dict() for p in profiles], indent=2) if fmt == "json"
                else format_table(profiles, markdown=fmt == "markdown"))
        if out:
            # Rewritten after every world count, so a run stopped at a large count keeps the smaller ones.
            Path(out).write_text(text + "\n")
    bar.close()
    print(text)
    return profiles


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of ``csd profile`` (and of ``python -m tools.profile``)."""
    p.add_argument("--num-envs", type=int, nargs="+", default=None,
                   help=f"world counts (default: {' '.join(map(str, NUM_ENVS['cuda']))}; "
                        f"{' '.join(map(str, NUM_ENVS['cpu']))} on the CPU)")
    p.add_argument("--steps", type=int, default=50, help="policy steps measured per world count")
    p.add_argument("--device", default="cuda:0" if torch.cuda.is_available() else "cpu",
                   help="warp/torch device (default: cuda:0 when present, else cpu)")
    p.add_argument("--format", choices=("table", "markdown", "json"), default="table",
                   help="aligned text, Markdown tables (as docs/PERFORMANCE.md quotes them) or JSON")
    p.add_argument("--out", default=None, help="also write the report to this file")
    p.add_argument("--config", default=None, help="run config.json (a TrainConfig) whose settings to profile")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="also profile full training iterations with this skill-discovery objective")
    p.add_argument("--iterations", type=int, default=3,
                   help="training iterations measured (and as many split by stage), after 2 warm-up ones")


def run_from_args(a: argparse.Namespace) -> list[Profile]:
    from csd.config import load

    num_envs = a.num_envs
    if num_envs is None:
        kind = torch.device(check_device(a.device, "--device")).type
        num_envs = NUM_ENVS[kind]
        if kind == "cpu":
            report_cpu_defaults("csd profile on the CPU", {"--num-envs": num_envs})
    cfg = load(TrainConfig, a.config) if a.config else None
    if cfg is not None and a.method is None:
        cfg = cfg.env
    return run(num_envs, a.steps, a.device, a.format, a.out, cfg=cfg, method=a.method, iterations=a.iterations)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(p)
    args = p.parse_args(argv)
    # As `csd profile`: stdout carries the report, and Warp would print its start-up and module loads there.
    wp.config.log_level = wp.LOG_WARNING
    run_from_args(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
