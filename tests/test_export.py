"""ONNX and TorchScript exports against the torch modules they come from (onnxruntime, dynamic batch)."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime
import pytest
import torch
from rsl_rl.models import MLPModel
from tensordict import TensorDict

from csd.export import ExportSpec, export
from csd.goal import GoalController
from csd.learn.encoder import SkillEncoder
from kernels.observations import POLICY_DIM, STATE_DIM, STATE_FIELDS, slices

S = slices(STATE_FIELDS)
NOMINAL = (0.0, 0.4, -0.8, 0.0, 0.4, -0.8, 0.0, -0.4, 0.8, 0.0, -0.4, 0.8)


def _actor(policy_dim: int, skill_dim: int) -> MLPModel:
    torch.manual_seed(0)
    obs = TensorDict({"policy": torch.zeros(1, policy_dim + skill_dim)}, batch_size=[1])
    actor = MLPModel(obs, {"actor": ["policy"]}, "actor", 12, hidden_dims=[32, 16], activation="elu",
                     obs_normalization=True,
                     distribution_cfg={"class_name": "rsl_rl.modules:GaussianDistribution", "init_std": 1.0,
                                       "std_type": "scalar"})
    # Non-trivial normaliser statistics, so a dropped normaliser would show.
    actor.update_normalization(TensorDict({"policy": 3.0 + 2.0 * torch.randn(64, policy_dim + skill_dim)}, batch_size=[64]))
    return actor.eval()


def _inputs(rng, n, skill_dim):
    policy_obs = rng.normal(size=(n, POLICY_DIM)).astype(np.float32)
    state = rng.normal(size=(n, STATE_DIM)).astype(np.float32)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    state[:, S["base_quat"]] = np.where(q[:, 3:] < 0, -q, q)
    goal = rng.uniform(-3, 3, size=(n, 3 if skill_dim == 3 else 2)).astype(np.float32)
    return policy_obs, state, goal


@pytest.mark.parametrize("skill_dim", [2, 3])
def test_exports_match_torch(tmp_path, skill_dim):
    actor = _actor(POLICY_DIM, skill_dim)
    torch.manual_seed(1)
    encoder = SkillEncoder(STATE_DIM, skill_dim, (32, 16)).eval()
    pos, quat = S["base_pos"], S["base_quat"]
    radius = 2.0
    spec = ExportSpec(POLICY_DIM, STATE_DIM, skill_dim, radius, (pos.start, pos.stop), (quat.start, quat.stop),
                      NOMINAL, 0.5, "joint_targets")
    info = export(actor, encoder, spec, tmp_path)
    assert json.loads((tmp_path / "export.json").read_text())["skill_dim"] == skill_dim
    assert max(info["onnx_max_abs_error"].values()) < 1e-5

    rng = np.random.default_rng(skill_dim)
    policy_obs, state, goal = _inputs(rng, 5, skill_dim)  # a batch size the export never saw
    with torch.no_grad():
        controller = GoalController(encoder, (pos.start, pos.stop), (quat.start, quat.stop), radius)
        z = controller(torch.from_numpy(state), torch.from_numpy(goal))
        obs = torch.cat((torch.from_numpy(policy_obs), z), dim=1)
        action = actor(TensorDict({"policy": obs}, batch_size=[5]))
        want_targets = (torch.tensor(NOMINAL) + 0.5 * action).numpy()
        want_latent = encoder(torch.from_numpy(state)).numpy()
    assert np.linalg.norm(z.numpy(), axis=1).max() <= radius + 1e-5

    def ort(name, feeds):
        return onnxruntime.InferenceSession(str(tmp_path / name), providers=["CPUExecutionProvider"]).run(None, feeds)[0]

    np.testing.assert_allclose(ort("goal_policy.onnx", {"policy_obs": policy_obs, "state": state, "goal": goal}),
                               want_targets, atol=1e-5)
    np.testing.assert_allclose(ort("policy.onnx", {"obs": obs.numpy()}), action.numpy(), atol=1e-5)
    np.testing.assert_allclose(ort("encoder.onnx", {"state": state}), want_latent, atol=1e-5)

    goal_jit = torch.jit.load(str(tmp_path / "goal_policy.pt"))
    policy_jit = torch.jit.load(str(tmp_path / "policy.pt"))
    with torch.no_grad():
        np.testing.assert_allclose(goal_jit(*(torch.from_numpy(a) for a in (policy_obs, state, goal))).numpy(),
                                   want_targets, atol=1e-5)
        np.testing.assert_allclose(policy_jit(obs).numpy(), action.numpy(), atol=1e-5)
