"""Training runs: :func:`train` builds the env and the runner (:class:`train.skill_runner.SkillRunner`) and
fills the run directory (:mod:`train.run_dir`).

``TrainConfig.iterations`` is the total: a resumed run carries on until it is reached. A resume runs the
checkpoint's own config (only the :data:`RESUMABLE` fields may change), leaves ``config.json`` and
``git.json`` as the run's start wrote them and appends what it ran and changed to ``resumes.json``. A run
with other settings that starts from a checkpoint's networks is a new run (``TrainConfig.init_from``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from collections.abc import Mapping
from datetime import datetime
from pathlib import Path

import torch

from csd.checks import existing_file, writable_folder
from csd.config import COMMAND_LINE, TrainConfig, differences, flag, resolve, to_dict
from csd.env.contract import SkillEnv
from csd.env.registry import DEFAULT_KIND
from train import run_dir as rd
from train.checkpoint import env_of, read_checkpoint, run_config
from train.skill_runner import SkillRunner, build_run

__all__ = ["INIT_FROM", "RESUMABLE", "SkillRunner", "init_from", "resumed_config", "train"]

RESUMABLE = ("iterations", "save_interval", "max_minutes", "keep_checkpoints", "device", "run_dir", "video_interval",
             "video_length", "video_envs")
"""The fields a resumed run may change (how long it runs, where, how it checkpoints and films); the others are the
run's."""


INIT_FROM = {"actor": True, "critic": True, "encoder": True, "optimizer": False, "iteration": False, "rng_env": False}
"""What ``TrainConfig.init_from`` takes of a checkpoint: the networks, φ and λ; optimisers, iteration and random
streams start afresh, as the new run's settings have them."""


def init_from(runner: SkillRunner, path: str | Path, loaded: dict | None = None, std: float = 0.0) -> None:
    """Load the :data:`INIT_FROM` parts of the checkpoint ``path`` (``loaded``: its contents, where read already)
    into a new run; a checkpoint of another method, skill dimension or network shape is refused by name.
    ``std`` > 0 replaces the loaded action noise std (``TrainConfig.init_from_std``)."""
    runner.load(path, load_cfg=INIT_FROM, loaded=loaded)
    if std > 0:
        with torch.no_grad():
            runner.alg.get_policy().distribution.std_param.fill_(std)


def resumed_config(stored: TrainConfig, asked: TrainConfig, checkpoint: str | Path,
                   given: Mapping[str, str] | None = None) -> TrainConfig:
    """``asked``, once it is known to be the checkpoint's run ``stored`` but for :data:`RESUMABLE` fields; a
    change to any other field is refused with its flag's name (and the file it came from, by ``given``: {dotted
    path: source}, as :func:`csd.config.resolve` takes it)."""
    given = given or {}
    changes = [(path, was, now) for path, was, now in differences(stored, asked)
               if path.split(".")[-1] not in RESUMABLE]
    if changes:
        def came(path: str) -> str:
            source = given.get(path, COMMAND_LINE)
            return "" if source == COMMAND_LINE else f" (from {source})"

        listed = "; ".join(f"{flag(path.split('.')[-1])} ({path}): the run's {was!r}, asked {now!r}{came(path)}"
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
          given: Mapping[str, str] | None = None, verbose: bool = False) -> Path:
    """Train (or resume) a run; returns its run directory.

    ``env=None`` builds the ANYmal-C env of ``cfg``; a given ``env`` (e.g. :class:`csd.env.pointmass.PointMassEnv`)
    is used as it is, once ``cfg`` is known to describe it (:func:`train.skill_runner.build_run`). Under torchrun
    (WORLD_SIZE > 1) every rank trains its own worlds with seed ``cfg.seed + RANK``; rank 0 writes.

    ``resume``: a checkpoint, read and checked before anything is built; ``cfg`` must be its run's config
    but for the :data:`RESUMABLE` fields (:func:`resumed_config`), and the run directory is the
    checkpoint's unless ``cfg.run_dir`` names one. ``given``: {dotted path: source} of the fields the user set
    (``None``: those that differ from the defaults), which override the presets of a new run
    (:func:`csd.config.resolve`, whose notes go to stderr) and name their source in a resume's refusal.
    ``verbose``: rsl-rl's description of the networks on stdout too (it always goes to ``networks.txt``).
    """
    rank = int(os.getenv("RANK", "0"))
    world_size = int(os.getenv("WORLD_SIZE", "1"))
    local_rank = int(os.getenv("LOCAL_RANK", "0")) if world_size > 1 else 0
    # A resumed run's config is the one its start resolved: only its device resolves again.
    resolved = resolve(cfg, given, stored=resume is not None, quick_cpu=True, local_rank=local_rank)
    cfg, device = resolved.config, resolved.config.device
    if rank == 0:
        for note in resolved.notes:
            print(note, file=sys.stderr)
    loaded = None
    if resume is not None:
        loaded = read_checkpoint(resume, resumable=True, map_location=device)
        stored = run_config(loaded, resume)
        cfg = resumed_config(stored, cfg, resume, given)
    start = None
    if resume is None and cfg.init_from:  # read before the env is built, so that a bad file costs nothing
        start = read_checkpoint(existing_file(cfg.init_from, "TrainConfig.init_from"), map_location=device)
    seed = cfg.seed + rank
    run_dir = _run_dir(cfg, resume)
    if resume is not None and not cfg.run_dir:
        cfg = dataclasses.replace(cfg, run_dir=stored.run_dir)  # the config as the run's start wrote it
    if resume is None and rank == 0 and rd.checkpoints(run_dir):
        raise ValueError(f"run directory {run_dir} already holds checkpoints; resume from one or choose another run_dir")
    if rank == 0:
        writable_folder(run_dir, "TrainConfig.run_dir", create=False)
    kind, settings = env_of(loaded) if loaded is not None else (DEFAULT_KIND, {})
    runner = build_run(cfg, run_dir, env, kind, settings, seed)
    if verbose and rank == 0:
        print(runner.networks, end="")
    if cfg.video_interval and runner.run_dir is not None:
        from train.play.clips import TrainingClips  # only now: GL and the encoders load only for clips

        runner.clips = TrainingClips(runner, cfg, run_dir)
    try:
        if resume is not None:
            runner.load(resume, loaded=loaded)
        elif start is not None:
            init_from(runner, cfg.init_from, start, cfg.init_from_std)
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
        elif rank == 0 and resume is None:
            print(f"nothing to train (--iterations {cfg.iterations}): {run_dir} holds the run's {rd.CONFIG}, {rd.GIT} "
                  f"and {rd.NETWORKS}")
        elif rank == 0:
            print(f"nothing to do: the checkpoint already has {runner.current_learning_iteration} of {cfg.iterations} iterations")
    finally:
        if runner.clips is not None:
            runner.clips.close()
        if runner.owns_process_group:
            torch.distributed.destroy_process_group()
    return run_dir
