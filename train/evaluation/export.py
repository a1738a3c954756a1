"""``csd eval export``: policy, encoder and goal-tracking controller to ONNX and TorchScript (:mod:`csd.export`),
and an inference-only checkpoint that the other commands read."""

from __future__ import annotations

from pathlib import Path

import torch

from train.checkpoint import read_checkpoint
from train.evaluation.loading import LoadedRun, require_latent_space
from train.evaluation.rollouts import write_json

INFERENCE_KEYS = ("actor_state_dict", "encoder_state_dict", "lagrange_state_dict", "iter", "infos", "csd", "config",
                  "env", "env_cfg")
"""What ``csd eval`` reads of a checkpoint (the critic, optimiser and random states are for training only)."""
OUTPUT_NAMES = {"joint_position": "joint_targets", "velocity": "velocity"}
"""The goal-tracking controller's output, by what the env's actions command (``ActionMeaning.target``)."""


def inference_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """Write the inference part of checkpoint ``src`` to ``dst``: every ``csd eval`` command reads it as it
    reads ``src``, training cannot resume from it."""
    loaded = read_checkpoint(src)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save({k: v for k, v in loaded.items() if k in INFERENCE_KEYS}, dst)
    return dst


def export_run(run: LoadedRun, out: Path) -> dict:
    """ONNX + TorchScript of the policy, φ and the goal-tracking controller (see :mod:`csd.export`), and the
    inference checkpoint (``inference.pt``, :func:`inference_checkpoint`). The controller outputs what the env's
    actions command (:attr:`csd.env.contract.SkillEnv.action_meaning`): joint position targets, or a velocity."""
    from csd.export import ExportSpec, export

    require_latent_space(run.config, run.path)
    meaning = run.env.action_meaning
    spec = ExportSpec(run.policy_dim, int(run.env.get_observations()["state"].shape[-1]), run.skill_dim, run.radius,
                      run.position_columns, run.quat_columns, meaning.offset, meaning.scale, OUTPUT_NAMES[meaning.target],
                      run.prior.distribution == "sphere", run.env.unique_quat)
    info = export(run.actor, run.encoder, spec, out)
    info |= run.describe()
    info["inference_checkpoint"] = inference_checkpoint(run.path, out / "inference.pt").name
    write_json(out / "export.json", info)
    return info
