"""Deployment exports: the policy, the encoder φ and a goal-tracking controller, to ONNX and TorchScript.

Files written by :func:`export` into one folder:

* ``policy.onnx`` / ``policy.pt``: ``obs`` (B, P + d) — the policy observation with z last — → ``actions`` (B, A);
  the observation normaliser is inside (rsl-rl's ``as_onnx`` / ``as_jit``).
* ``encoder.onnx`` / ``encoder.pt``: ``state`` (B, S) raw → ``latent`` (B, d).
* ``goal_policy.onnx`` / ``goal_policy.pt``: (``policy_obs`` (B, P) without z, ``state`` (B, S), ``goal`` (B, 2 | 3)
  x, y [m] (, yaw [rad])) → ``targets`` (B, A) = offset + scale · action, what the env's actions command
  (``csd.env.contract.ActionMeaning``): for the ANYmal the offset is the nominal joint angles and the scale the
  action scale, so ``targets`` are joint position targets [rad] in the canonical joint order; for the point
  mass a velocity [m/s]. z_des is computed inside by :class:`csd.goal.GoalController`.
* ``export.json``: the dimensions, names, the skill radius, offset/scale, and the largest difference
  between onnxruntime and torch on random inputs of each ONNX file.

Batch size is dynamic in every file.
"""

from __future__ import annotations

import copy
import json
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from rsl_rl.models import MLPModel
from torch import nn

from csd.goal import GoalController


class GoalTrackingPolicy(nn.Module):
    """(policy observation without z, raw state, goal) → offset + scale · π(obs ⊕ z_des).

    Args:
        policy: a deterministic actor taking the concatenated observation (B, P + d) (e.g. ``MLPModel.as_onnx()``).
        controller: the goal controller producing z_des (B, d).
        offset: (A,) added to the scaled action (nominal joint angles [rad] for the ANYmal).
        scale: multiplies the action (the action scale [rad] for the ANYmal).
    """

    def __init__(self, policy: nn.Module, controller: GoalController, offset: torch.Tensor, scale: float) -> None:
        super().__init__()
        self.policy = policy
        self.controller = controller
        self.register_buffer("offset", offset.detach().clone().float())
        self.scale = float(scale)

    def forward(self, policy_obs: torch.Tensor, state: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        z = self.controller(state, goal)
        action = self.policy(torch.cat((policy_obs, z), dim=1))
        return self.offset + self.scale * action


@dataclass(frozen=True)
class ExportSpec:
    """What the exported controller needs to know about the run.

    Attributes:
        policy_dim: P, the policy observation width without z.
        state_dim: S, the width of the raw state φ reads.
        skill_dim: d.
        radius: the skill radius R.
        unit_length: the goal skills are unit vectors (see :class:`csd.goal.GoalController`).
        position_columns: (start, stop) of the base position in the state.
        quat_columns: (start, stop) of the base quaternion (x, y, z, w) in the state, or ``None``.
        unique_quat: that quaternion is kept to w ≥ 0 (the env's ``unique_quat``).
        offset: (A,) offset of the targets (the env's ``ActionMeaning``: the nominal joint angles, or zeros).
        scale: scale of the targets (the env's ``ActionMeaning``: the action scale [rad], or the speed [m/s]).
        target_name: name of the controller's output (``joint_targets`` or ``velocity``).
    """

    policy_dim: int
    state_dim: int
    skill_dim: int
    radius: float
    position_columns: tuple[int, int]
    quat_columns: tuple[int, int] | None
    offset: tuple[float, ...]
    scale: float
    target_name: str
    unit_length: bool = False
    unique_quat: bool = False


def _onnx(module: nn.Module, inputs: tuple[torch.Tensor, ...], path: Path, input_names: list[str], output_name: str) -> float:
    """Write ``module`` to ONNX with a dynamic batch axis; return max |onnxruntime − torch| on ``inputs``."""
    import onnxruntime

    module.eval()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            module, inputs, str(path), dynamo=False, opset_version=18, input_names=input_names,
            output_names=[output_name], dynamic_axes={n: {0: "batch"} for n in [*input_names, output_name]},
        )
    session = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {n: x.numpy() for n, x in zip(input_names, inputs)})[0]
    with torch.no_grad():
        want = module(*inputs).numpy()
    return float(np.max(np.abs(got - want)))


def random_goals(count: int, columns: int, generator: torch.Generator, extent: float = 3.0) -> torch.Tensor:
    """Goals (count, columns) uniform in ±extent [m] (and a yaw in ±π when columns = 3), for export checks."""
    g = (2.0 * torch.rand(count, columns, generator=generator) - 1.0) * extent
    if columns == 3:
        g[:, 2] *= torch.pi / extent
    return g


def export(actor: MLPModel, encoder: nn.Module, spec: ExportSpec, out: str | Path, batch: int = 8, seed: int = 0) -> dict:
    """Write the ONNX and TorchScript files (see the module doc) into ``out``; returns the ``export.json`` content.

    Everything is exported from CPU copies; ``actor`` and ``encoder`` are left untouched.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    generator = torch.Generator().manual_seed(seed)
    onnx_policy = actor.as_onnx().to("cpu").eval()
    jit_policy = actor.as_jit().to("cpu").eval()
    encoder_cpu = _cpu_copy(encoder)
    controller = GoalController(encoder_cpu, spec.position_columns, spec.quat_columns, spec.radius, spec.unit_length,
                                spec.unique_quat)
    goal_policy = GoalTrackingPolicy(onnx_policy, controller, torch.tensor(spec.offset), spec.scale).eval()
    goal_columns = 3 if spec.quat_columns is not None and spec.skill_dim == 3 else 2

    obs = torch.randn(batch, spec.policy_dim + spec.skill_dim, generator=generator)
    state = torch.randn(batch, spec.state_dim, generator=generator)
    if spec.quat_columns is not None:
        q0, q1 = spec.quat_columns
        quat = torch.randn(batch, 4, generator=generator)
        quat = quat / quat.norm(dim=1, keepdim=True)
        state[:, q0:q1] = torch.where(quat[:, 3:] < 0, -quat, quat) if spec.unique_quat else quat
    goal = random_goals(batch, goal_columns, generator)
    policy_obs = obs[:, : spec.policy_dim]

    errors = {
        "policy.onnx": _onnx(onnx_policy, (obs,), out / "policy.onnx", ["obs"], "actions"),
        "encoder.onnx": _onnx(encoder_cpu, (state,), out / "encoder.onnx", ["state"], "latent"),
        "goal_policy.onnx": _onnx(goal_policy, (policy_obs, state, goal), out / "goal_policy.onnx",
                                  ["policy_obs", "state", "goal"], spec.target_name),
    }
    # TorchScript is deprecated in torch ≥ 2.10 but still what robot stacks load; the tracer also warns
    # about the controller's static goal-width branch, which is fixed per exported file.
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.jit.script(jit_policy).save(str(out / "policy.pt"))
        torch.jit.trace(encoder_cpu, (state,)).save(str(out / "encoder.pt"))
        torch.jit.trace(goal_policy, (policy_obs, state, goal)).save(str(out / "goal_policy.pt"))
    info = {
        "files": {
            "policy": {"onnx": "policy.onnx", "torchscript": "policy.pt", "inputs": {"obs": spec.policy_dim + spec.skill_dim},
                       "outputs": {"actions": len(spec.offset)}},
            "encoder": {"onnx": "encoder.onnx", "torchscript": "encoder.pt", "inputs": {"state": spec.state_dim},
                        "outputs": {"latent": spec.skill_dim}},
            "goal_policy": {"onnx": "goal_policy.onnx", "torchscript": "goal_policy.pt",
                            "inputs": {"policy_obs": spec.policy_dim, "state": spec.state_dim, "goal": goal_columns},
                            "outputs": {spec.target_name: len(spec.offset)}},
        },
        "skill_dim": spec.skill_dim,
        "skill_radius": spec.radius,
        "unit_length_skills": spec.unit_length,
        "position_columns": list(spec.position_columns),
        "quat_columns": list(spec.quat_columns) if spec.quat_columns is not None else None,
        "unique_quat": spec.unique_quat,
        "target_offset": list(spec.offset),
        "target_scale": spec.scale,
        "onnx_max_abs_error": errors,
    }
    (out / "export.json").write_text(json.dumps(info, indent=2) + "\n")
    return info


def _cpu_copy(module: nn.Module) -> nn.Module:
    return copy.deepcopy(module).to("cpu").eval()
