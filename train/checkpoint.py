"""Reading csd checkpoints, without building anything: their contents, run config and env.

A checkpoint (``SkillRunner.save``) holds rsl-rl's states, ``csd`` (the signature a run must share to load
it), ``config`` (the run's :class:`csd.config.TrainConfig`), ``env`` (``{"kind", "settings"}``, see
:mod:`csd.env.registry`), the random streams and, where the env has them, its episodes (``env_state``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from csd.checks import existing_file
from csd.config import LEGACY, SkillConfig, TrainConfig, from_dict
from csd.env.pointmass import PointMassEnv
from csd.env.registry import DEFAULT_KIND
from robots import get_robot

TRAINING_KEYS = ("critic_state_dict", "optimizer_state_dict", "encoder_optimizer_state_dict",
                 "lagrange_optimizer_state_dict")
"""What a checkpoint needs beyond what ``csd eval`` reads to resume training."""
SIGNATURE_DEFAULTS = {"prior": "paper", "encoder_input": "full", "lipschitz": "dual",
                      "encoder_activation": LEGACY[SkillConfig]["encoder_activation"]}
"""What a checkpoint whose signature predates these fields was trained with."""
_DERIVED = ("num_envs", "episode_length", "skill_dim")
"""Point-mass settings that a checkpoint before ``env`` records stored, though the run's config gives them."""


def _unreadable(path: Path, error: Exception) -> str:
    """Why torch cannot read ``path``, in the words of what the file is."""
    with path.open("rb") as f:
        head = f.read(512)
    if not head:
        return "the file is empty"
    if head.startswith(b"PK"):  # a zip archive: torch's own format
        return "the file is truncated or damaged (a copy or a write that did not finish?)"
    try:
        head.decode("utf-8")
        is_text = b"\0" not in head
    except UnicodeDecodeError:
        is_text = False
    if is_text:
        return "it is a text file, not a torch checkpoint"
    return f"it is not a torch checkpoint ({type(error).__name__}: {error})"


def read_checkpoint(path: str | Path, resumable: bool = False, map_location: str = "cpu") -> dict:
    """The contents of a csd checkpoint, read without building anything; a file that is missing, not a torch
    file, truncated, not csd's or (``resumable``) one training cannot continue from is refused by name."""
    path = existing_file(path, "checkpoint")
    try:
        loaded = torch.load(path, weights_only=False, map_location=map_location)
    except Exception as e:
        raise ValueError(f"checkpoint {path} cannot be read: {_unreadable(path, e)}") from e
    if not isinstance(loaded, dict) or "csd" not in loaded:
        raise ValueError(f"{path} is not a csd checkpoint (it has no 'csd' signature)")
    missing = [k for k in ("config", "actor_state_dict", "encoder_state_dict") if k not in loaded]
    if missing:
        raise ValueError(f"checkpoint {path} lacks {missing}; it was not written by csd's runner")
    if resumable and any(k not in loaded for k in TRAINING_KEYS):
        raise ValueError(f"checkpoint {path} is an inference-only file (as `csd eval export` writes): it has no "
                         "critic or optimiser states, so training cannot resume from it; resume from the run's "
                         "model_<k>.pt")
    return loaded


def run_config(loaded: dict, path: str | Path) -> TrainConfig:
    """The run config stored in a checkpoint (fields it predates take what that version ran with: their
    ``csd.config.LEGACY`` value, else their default). A point-mass checkpoint from before the ``env`` record
    stored its world count and episode length only in the env's settings."""
    try:
        cfg = from_dict(TrainConfig, loaded["config"], where=f"{path}:config", legacy=True)
    except (TypeError, ValueError) as e:
        raise ValueError(f"checkpoint {path} has a run config this version cannot read: {e}") from e
    legacy = loaded.get("env_cfg")
    if "env" not in loaded and isinstance(legacy, dict):
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(
            cfg.env, num_envs=int(legacy["num_envs"]), episode_length=int(legacy["episode_length"])))
    return cfg


def require_robot(robot: str, loaded: dict, path: str | Path) -> TrainConfig:
    """The run config of the checkpoint ``loaded`` (read from ``path``), refused where ``robot`` (a ``--robot``
    flag; empty: any) is not the robot it trained: a policy runs on the robot it learnt on, never another."""
    cfg = run_config(loaded, path)
    if not robot:
        return cfg
    try:
        get_robot(robot)
    except ValueError as e:
        raise ValueError(f"--robot {robot}: {e}") from None
    kind = env_of(loaded)[0]
    if kind != DEFAULT_KIND:
        raise ValueError(f"--robot {robot}: {path} is a {kind} run, which has no robot")
    trained = cfg.env.scene.robot
    if robot != trained:
        raise ValueError(f"--robot {robot}: {path} trained the {trained}, and a policy runs on the robot it "
                         f"trained; drop --robot or pass --robot {trained}")
    return cfg


def env_of(loaded: dict) -> tuple[str, dict]:
    """``(kind, settings)`` of a checkpoint's env. A checkpoint that predates the ``env`` record is the point
    mass's when it stores the point mass's settings (``env_cfg``), else the ANYmal env's."""
    if "env" in loaded:
        return loaded["env"]["kind"], dict(loaded["env"]["settings"])
    legacy = loaded.get("env_cfg")
    if isinstance(legacy, dict):
        return PointMassEnv.kind, {k: v for k, v in legacy.items() if k not in _DERIVED}
    return DEFAULT_KIND, {}
