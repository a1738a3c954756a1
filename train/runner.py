"""Training runs: :func:`train` builds the env and the runner (:class:`train.skill_runner.SkillRunner`) and
fills the run directory (:mod:`train.run_dir`).

``TrainConfig.iterations`` is the total: a resumed run carries on until it is reached. A resume runs the
checkpoint's own config (only the :data:`RESUMABLE` fields may change), leaves ``config.json`` and
``git.json`` as the run's start wrote them and appends what it ran and changed to ``resumes.json``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
from collections.abc import Collection
from datetime import datetime
from pathlib import Path
from typing import Any

import torch

from csd.checks import check_device, writable_folder
from csd.config import (EnvConfig, TrainConfig, differences, flag, flag_text, preset, report_cpu_defaults, to_dict,
                        with_robot_defaults)
from csd.env.contract import SkillEnv
from csd.env.registry import DEFAULT_KIND
from train import run_dir as rd
from train.checkpoint import env_of, read_checkpoint, run_config
from train.skill_runner import SkillRunner, build_run

__all__ = ["QUICK_CPU", "RESUMABLE", "SkillRunner", "apply_variant", "resumed_config", "train", "variant_preset"]

QUICK_CPU = {"env.num_envs": 16, "iterations": 10}
"""The quick CPU run of ``--device auto`` without CUDA: these fields, where they were not given."""
RESUMABLE = ("iterations", "save_interval", "max_minutes", "keep_checkpoints", "device", "run_dir")
"""The fields a resumed run may change (how long it runs, where, and how it checkpoints); the others are the run's."""


def variant_preset(env: EnvConfig, variant: str) -> dict[str, Any]:
    """The fields (dotted paths) that one of the paper's ablations (appendix) sets, given the run's ``env``.

    * ``full``: termination on base contact (and every configured extrinsic term);
    * ``intrinsic-only``: no extrinsic terms, no termination;
    * ``termination``: no extrinsic terms, termination on base contact;
    * ``contact-avoidance``: termination and the ``collisions`` term alone (its configured weight, else
      the default).
    """
    if variant == "full":
        return {"env.terminate_on_base_contact": True}
    if variant in ("intrinsic-only", "termination"):
        return {"env.reward_terms": (), "env.reward_weights": (),
                "env.terminate_on_base_contact": variant == "termination"}
    if variant == "contact-avoidance":
        weights = dict(zip(env.reward_terms, env.reward_weights))
        if "collisions" not in weights:
            default = EnvConfig()
            weights = dict(zip(default.reward_terms, default.reward_weights))
        return {"env.reward_terms": ("collisions",), "env.reward_weights": (weights["collisions"],),
                "env.terminate_on_base_contact": True}
    raise ValueError(f"TrainConfig.variant: unknown variant {variant!r}")


def apply_variant(cfg: TrainConfig, given: Collection[str]) -> TrainConfig:
    """``cfg`` with its variant's preset (:func:`variant_preset`) in the fields not in ``given`` (dotted paths); a
    given field that the variant sets otherwise is refused, in one line that names the variant and the flags."""
    values = variant_preset(cfg.env, cfg.variant)
    clashes = [(path, value, functools.reduce(getattr, path.split("."), cfg)) for path, value in values.items()]
    clashes = [clash for clash in clashes if clash[0] in given and clash[1] != clash[2]]
    if clashes:
        given_flags = " ".join(flag_text(path.split(".")[-1], now) for path, _, now in clashes)
        preset_flags = " ".join(flag_text(path.split(".")[-1], value) for path, value, _ in clashes)
        raise ValueError(f"{given_flags} contradicts --variant {cfg.variant}, which sets {preset_flags}: drop the "
                         "flag, or choose the --variant that has it")
    return preset(cfg, values, given)[0]


def _resolve_device(cfg: TrainConfig, local_rank: int, given: Collection[str], quick: bool = True
                    ) -> tuple[TrainConfig, str]:
    """The device of ``cfg.device``; ``auto`` without CUDA (and ``quick``) also sets the :data:`QUICK_CPU`
    fields that are not in ``given`` (dotted paths)."""
    if cfg.device != "auto":
        return cfg, check_device(cfg.device, "TrainConfig.device")
    if torch.cuda.is_available():
        return cfg, f"cuda:{local_rank}"
    if not quick:
        return cfg, "cpu"
    cfg, applied = preset(cfg, QUICK_CPU, given)
    report_cpu_defaults("no CUDA device: a quick CPU run", {flag(p.split(".")[-1]): v for p, v in applied.items()})
    return cfg, "cpu"


def resumed_config(stored: TrainConfig, asked: TrainConfig, checkpoint: str | Path) -> TrainConfig:
    """``asked``, once it is known to be the checkpoint's run ``stored`` but for :data:`RESUMABLE` fields; a
    change to any other field is refused with its flag's name."""
    changes = [(path, was, now) for path, was, now in differences(stored, asked)
               if path.split(".")[-1] not in RESUMABLE]
    if changes:
        listed = "; ".join(f"{flag(path.split('.')[-1])} ({path}): the run's {was!r}, asked {now!r}"
                           for path, was, now in changes)
        raise ValueError(f"checkpoint {checkpoint}: a resumed run keeps its own config, and this would change it: "
                         f"{listed}. A resume may change only {', '.join(flag(n) for n in RESUMABLE)}; "
                         "start a new run to change the rest")
    return asked


def _run_dir(cfg: TrainConfig, resume: str | None) -> Path:
    if cfg.run_dir:
        return Path(cfg.run_dir)
    if resume is not None:
        return Path(resume).resolve().parent
    return rd.default_run_dir(cfg.objective.method)


def train(cfg: TrainConfig, resume: str | None = None, env: SkillEnv | None = None,
          given: Collection[str] | None = None, verbose: bool = False) -> Path:
    """Train (or resume) a run; returns its run directory.

    ``env=None`` builds the ANYmal-C env of ``cfg``; a given ``env`` (e.g. :class:`csd.env.pointmass.PointMassEnv`)
    is used as it is. Under torchrun (WORLD_SIZE > 1) every rank trains its own worlds with seed ``cfg.seed + RANK``; rank 0 writes.

    ``resume``: a checkpoint, read and checked before anything is built; ``cfg`` must be its run's config
    but for the :data:`RESUMABLE` fields (:func:`resumed_config`), and the run directory is the
    checkpoint's unless ``cfg.run_dir`` names one. ``given``: the fields (dotted paths) the user set, which
    the presets of a new run keep (``None``: those that differ from the defaults): the variant's
    (:func:`apply_variant`, which refuses a given field it contradicts) and the quick CPU run's of
    ``device="auto"``.
    ``verbose``: rsl-rl's description of the networks on stdout too (it always goes to ``networks.txt``).
    """
    rank = int(os.getenv("RANK", "0"))
    world_size = int(os.getenv("WORLD_SIZE", "1"))
    local_rank = int(os.getenv("LOCAL_RANK", "0")) if world_size > 1 else 0
    if given is None:
        given = {path for path, _, _ in differences(TrainConfig(), cfg)}
    cfg, device = _resolve_device(cfg, local_rank, given, quick=resume is None)
    if resume is None:  # a resumed run's config is the one its start resolved
        cfg = with_robot_defaults(apply_variant(cfg, given), given)
    if env is not None:
        # The config describes the run's env truthfully, so that its checkpoints rebuild that env.
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(
            cfg.env, num_envs=env.num_envs, episode_length=int(env.max_episode_length)))
    loaded = None
    if resume is not None:
        loaded = read_checkpoint(resume, resumable=True, map_location=device)
        stored = run_config(loaded, resume)
        cfg = resumed_config(stored, cfg, resume)
    seed = cfg.seed + rank
    run_dir = _run_dir(cfg, resume)
    if resume is not None and not cfg.run_dir:
        cfg = dataclasses.replace(cfg, run_dir=stored.run_dir)  # the config as the run's start wrote it
    if resume is None and rank == 0 and rd.checkpoints(run_dir):
        raise ValueError(f"run directory {run_dir} already holds checkpoints; resume from one or choose another run_dir")
    if rank == 0:
        writable_folder(run_dir, "TrainConfig.run_dir", create=False)
    kind, settings = env_of(loaded) if loaded is not None else (DEFAULT_KIND, {})
    runner = build_run(cfg, device, run_dir, env, kind, settings, seed)
    if verbose and rank == 0:
        print(runner.networks, end="")
    try:
        if resume is not None:
            runner.load(resume, loaded=loaded)
        remaining = cfg.iterations - runner.current_learning_iteration
        if runner.run_dir is not None:
            writable_folder(run_dir, "TrainConfig.run_dir")
            resumed = resume is not None
            rd.write_once(run_dir / rd.CONFIG, json.dumps(to_dict(cfg), indent=2) + "\n", keep=resumed)
            rd.write_once(run_dir / rd.GIT, json.dumps(rd.git_revision(), indent=2) + "\n", keep=resumed)
            rd.write_once(run_dir / rd.NETWORKS, runner.networks, keep=resumed)
            if resumed and remaining > 0:
                changed = {path: [was, now] for path, was, now in differences(stored, cfg) if path != "run_dir"}
                rd.record_resume(run_dir, {
                    "time": datetime.now().isoformat(timespec="seconds"), "checkpoint": str(Path(resume).resolve()),
                    "from_iteration": runner.current_learning_iteration, "to_iteration": cfg.iterations,
                    "device": device, "changed": changed, "git": rd.git_revision(),
                })
        # A resume that restored the env's state continues its episodes; any other start begins them all at once.
        fresh_episodes = resume is None or "env_state" not in loaded or runner.is_distributed
        if remaining > 0:
            runner.learn(remaining, init_at_random_ep_len=cfg.random_episode_start and fresh_episodes)
        elif rank == 0:
            print(f"nothing to do: the checkpoint already has {runner.current_learning_iteration} of {cfg.iterations} iterations")
    finally:
        if runner.owns_process_group:
            torch.distributed.destroy_process_group()
    return run_dir
