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
worlds, with the training runner its caller builds (``train``; :data:`tools.profile.training.RunnerFactory`):

* the full iteration (collect ``num_steps_per_env`` steps, returns, PPO update, encoder update), as
  ``SkillRunner.learn`` runs it, after warm-up iterations (graph captures), and its two phases by the
  runner's own clock (``collection_ms_per_iteration``, ``learning_ms_per_iteration``): unsynchronised,
  so what the host's launches hide behind the device's work stays hidden, as in training;
* per stage: the runner's loop body run stage by stage with a device synchronisation between stages,
  everything as it runs in training: on CUDA the env's physics graph is one ``physics`` stage (launched
  kernel by kernel its solver is many times slower, which would swamp the split; the env split above
  has its parts), the learning stages graphed where they are.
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

The parts: :mod:`tools.profile.timing` (clocks), :mod:`tools.profile.env`, :mod:`tools.profile.training`
and :mod:`tools.profile.report`. Used by ``csd profile`` (:mod:`train.profiling`).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from tqdm import tqdm

from csd.checks import check_device, writable_folder
from csd.config import METHODS, EnvConfig, TrainConfig
from tools.profile.env import profile_env
from tools.profile.report import Profile, format_table
from tools.profile.training import RunnerFactory, profile_train

NUM_ENVS = {"cuda": (1024, 4096, 16384), "cpu": (16, 64)}
"""Default ``--num-envs`` by device type."""


@dataclass(frozen=True)
class ProfileOptions:
    """What ``csd profile`` measures and how it reports (its flags of the same names).

    Attributes:
        num_envs: the world counts, each profiled in turn.
        device: warp/torch device.
        steps: policy steps measured per world count.
        format: ``table`` (aligned text), ``markdown`` (as docs/PERFORMANCE.md quotes it) or ``json``.
        out: also write the report to this file.
        method: also profile training with this objective (it overrides a training config's).
        iterations: training iterations measured (and as many split by stage), after two warm-up iterations.
    """

    num_envs: Sequence[int]
    device: str
    steps: int = 50
    format: str = "table"
    out: str | None = None
    method: str | None = None
    iterations: int = 3


def run(options: ProfileOptions, build_runner: RunnerFactory, cfg: EnvConfig | TrainConfig | None = None
        ) -> list[Profile]:
    """Profile each world count; with ``options.method`` (or a :class:`TrainConfig` as ``cfg``) training too, on
    the runners ``build_runner`` builds.

    ``cfg``: the env settings (an :class:`EnvConfig`) or a whole training config whose env, network
    and update settings are profiled (training too, with its own method unless ``options.method`` names another).
    """
    num_envs, steps, device, fmt = options.num_envs, options.steps, options.device, options.format
    out, method, iterations = options.out, options.method, options.iterations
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
            p.train = profile_train(replace(train_cfg, env=replace(base, num_envs=n)), device, iterations, build_runner)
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
    """The flags of ``csd profile``."""
    p.add_argument("--num-envs", type=int, nargs="+", default=None,
                   help=f"world counts (default: {' '.join(map(str, NUM_ENVS['cuda']))}; "
                        f"{' '.join(map(str, NUM_ENVS['cpu']))} on the CPU)")
    p.add_argument("--steps", type=int, default=50, help="policy steps measured per world count")
    p.add_argument("--device", default="auto", help="warp/torch device: cuda:N, cpu, or auto (CUDA when present, "
                   "else the CPU; default: auto)")
    p.add_argument("--format", choices=("table", "markdown", "json"), default="table",
                   help="aligned text, Markdown tables (as docs/PERFORMANCE.md quotes them) or JSON")
    p.add_argument("--out", default=None, help="also write the report to this file")
    p.add_argument("--config", default=None, help="a run's config.json (a TrainConfig): profile its env and its "
                   "training (its method, unless --method names another)")
    p.add_argument("--robot", default=None, help="the robot, one of robots/, at its defaults (default: the "
                   "config's, else anymal_c)")
    p.add_argument("--method", choices=METHODS, default=None,
                   help="also profile full training iterations with this skill-discovery objective")
    p.add_argument("--iterations", type=int, default=3,
                   help="training iterations measured (and as many split by stage), after 2 warm-up ones")

