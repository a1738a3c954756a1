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
    inference checkpoint (``inference.pt``, :func:`inference_checkpoint`). An env with a Newton scene takes
    joint position targets about its robot's nominal pose; the controller outputs those targets."""
    from csd.export import ExportSpec, export

    require_latent_space(run.config, run.path)
    scene = run.env.scene
    if scene is not None:
        offset = tuple(float(q) for q in scene.robot.nominal_q)
        scale, name = run.config.env.control.action_scale, "joint_targets"
    else:
        offset, scale, name = (0.0,) * int(run.env.num_actions), 1.0, "actions"
    spec = ExportSpec(run.policy_dim, int(run.env.get_observations()["state"].shape[-1]), run.skill_dim, run.radius,
                      run.position_columns, run.quat_columns, offset, scale, name, run.prior.distribution == "sphere")
    info = export(run.actor, run.encoder, spec, out)
    info |= run.describe()
    info["inference_checkpoint"] = inference_checkpoint(run.path, out / "inference.pt").name
    write_json(out / "export.json", info)
    return info
