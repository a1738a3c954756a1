"""The profiler's report: the profiles of the env and of training, as JSON dictionaries and as tables."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field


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

