"""Timing on the device for the profiler: synchronised wall time of calls and of named stages, the solver's
iterations per solve, and peak device memory."""

from __future__ import annotations

import contextlib
import gc
import time
from collections import defaultdict
from collections.abc import Callable, Iterator

import torch
import warp as wp


def sync(device: str) -> None:
    wp.synchronize_device(device)
    if device.startswith("cuda"):
        torch.cuda.synchronize(device)


@contextlib.contextmanager
def gc_held() -> Iterator[None]:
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


def time_calls(fn: Callable[[], None], steps: int, device: str) -> float:
    """Seconds per call of ``fn`` over ``steps`` calls."""
    with gc_held():
        sync(device)
        t0 = time.perf_counter()
        for _ in range(steps):
            fn()
        sync(device)
    return (time.perf_counter() - t0) / steps


class StageClock:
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
        sync(self.device)
        self._children.append(0.0)
        t0 = time.perf_counter()
        try:
            yield
        finally:
            sync(self.device)
            elapsed = time.perf_counter() - t0
            inner = self._children.pop()
            self.ms[name] += 1e3 * (elapsed - inner) / self.divisor
            if self._children:
                self._children[-1] += elapsed
            if name in self.probes:
                self.probes[name]()


class SolverIterations:
    """The most iterations any world's solve took, per probed solve (a host read: stage split only)."""

    def __init__(self, scene) -> None:
        self.scene = scene
        self.maxima: list[int] = []

    def __call__(self) -> None:
        self.maxima.append(int(wp.to_torch(self.scene.solver_iterations).max()))

    @property
    def mean(self) -> float:
        return sum(self.maxima) / len(self.maxima)



@contextlib.contextmanager
def clocked(clock: StageClock, *parts, graphed: bool = False) -> Iterator[None]:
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


def reset_peak_memory(device: str) -> None:
    # Warp's high-water mark cannot be reset: the previous world count's env and runner must be gone
    # (they may hold reference cycles) so that, over ascending world counts, the mark is this count's.
    gc.collect()
    # torch's memory-stat calls do not initialise CUDA themselves and fail before its first use.
    torch.cuda.init()
    torch.cuda.reset_peak_memory_stats(device)


def peak_bytes_per_world(device: str, num_envs: int) -> float:
    """Warp's mempool high-water mark (since the process started) plus torch's peak (since its last reset)."""
    warp_peak = wp.get_mempool_used_mem_high(device) if wp.is_mempool_enabled(device) else 0
    return (warp_peak + torch.cuda.max_memory_allocated(device)) / num_envs

