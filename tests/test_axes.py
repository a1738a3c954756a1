"""``csd eval axes``: the probe moves' latent steps against known φ, and the command end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from csd.goal import replace_yaw
from train.cli import main
from train.evaluation import axes

POSITION, QUAT = (3, 6), (6, 10)


def _states(rng: np.random.Generator, count: int) -> torch.Tensor:
    """Raw states (count, 12): filler, the base position, a level quaternion of yaw in ±2 rad, filler."""
    s = torch.from_numpy(rng.normal(size=(count, 12)))
    level = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=s.dtype).expand(count, 4)
    s[:, QUAT[0]:QUAT[1]] = replace_yaw(level, torch.from_numpy(rng.uniform(-2.0, 2.0, count)))
    return s


def _yaw(q: torch.Tensor) -> torch.Tensor:
    """The Z-Y-X yaw of (x, y, z, w) quaternions, written out as a reference."""
    return torch.atan2(2 * (q[:, 3] * q[:, 2] + q[:, 0] * q[:, 1]), 1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2))


def test_the_probes_of_a_linear_phi_recover_its_matrix():
    rng = np.random.default_rng(0)
    A = torch.from_numpy(rng.normal(size=(3, 3)))

    def phi(s):
        x, y = s[:, POSITION[0]], s[:, POSITION[0] + 1]
        return torch.stack((x, y, _yaw(s[:, QUAT[0]:QUAT[1]])), 1) @ A.T + s[:, :3].sum(1, keepdim=True)

    r = axes.sensitivity(phi, _states(rng, 50), POSITION, QUAT)
    expected = A.numpy() @ np.diag([size for _, size in axes.PROBES])
    np.testing.assert_allclose(list(r["column_norm"].values()), np.linalg.norm(expected, axis=0), atol=1e-9)
    np.testing.assert_allclose(r["singular_values"], np.linalg.svd(expected, compute_uv=False), atol=1e-9)
    normal = np.cross(expected[:, 0], expected[:, 1])
    outside = abs(normal @ expected[:, 2]) / np.linalg.norm(normal) / np.linalg.norm(expected[:, 2])
    assert r["turn_outside_moves"] == pytest.approx(outside)


def test_a_phi_blind_to_heading_has_no_turn_step():
    rng = np.random.default_rng(1)
    r = axes.sensitivity(lambda s: s[:, POSITION[0]:POSITION[0] + 2] * 3.0, _states(rng, 20), POSITION, QUAT)
    assert r["column_norm"]["yaw"] == pytest.approx(0.0, abs=1e-12)
    assert r["column_norm"]["x"] == pytest.approx(3.0) and r["column_norm"]["y"] == pytest.approx(3.0)
    assert r["turn_outside_moves"] is None


def test_a_turn_that_reads_as_a_move_has_no_heading_axis():
    rng = np.random.default_rng(2)

    def phi(s):  # turning the base by θ reads as moving it θ m along x
        p = s[:, POSITION[0]:POSITION[0] + 2]
        x = p[:, 0] + _yaw(s[:, QUAT[0]:QUAT[1]])
        return torch.stack((x, p[:, 1], x + p[:, 1]), 1)

    r = axes.sensitivity(phi, _states(rng, 20), POSITION, QUAT)
    assert r["column_norm"]["yaw"] == pytest.approx(0.5 * np.sqrt(2))
    assert r["turn_outside_moves"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("unique_quat", [False, True])
def test_a_phi_of_the_raw_quaternion_tears_at_yaw_pi_only_on_the_unique_cover(unique_quat):
    rng = np.random.default_rng(3)
    A = torch.from_numpy(rng.normal(size=(3, 4)))
    states = _states(rng, 10)
    if not unique_quat:  # as integrated, on either cover
        states[:, QUAT[0]:QUAT[1]] *= torch.from_numpy(rng.choice([-1.0, 1.0], size=(10, 1)))
    r = axes.sensitivity(lambda s: s[:, QUAT[0]:QUAT[1]] @ A.T, states, POSITION, QUAT, unique_quat)
    # A level base turned from yaw ∓ε to ±ε (ε = WRAP_TURN / 2): about 0 only q_z moves, by 2 sin(ε/2); about π
    # q_w moves as much, or, flipped to w ≥ 0, q_z jumps by 2 cos(ε/2).
    half = axes.WRAP_TURN / 4
    z, w = np.linalg.norm(A.numpy()[:, 2]), np.linalg.norm(A.numpy()[:, 3])
    pi_step = 2 * np.cos(half) * z if unique_quat else 2 * np.sin(half) * w
    assert r["wrap_turn"]["through_pi"] == pytest.approx(pi_step, rel=1e-9)
    assert r["wrap_turn"]["through_zero"] == pytest.approx(2 * np.sin(half) * z, rel=1e-9)


def test_a_subset_of_the_steps_carries_its_share_of_the_skill_error_and_the_constraint():
    rng = np.random.default_rng(5)
    e, c = rng.exponential(size=(6, 50)), rng.normal(size=(6, 50))
    chosen, valid = rng.random((6, 50)) < 0.1, rng.random((6, 50)) < 0.9
    r = axes.subset_shares(e, c, chosen, valid)
    mine = [(e[b, t], c[b, t], chosen[b, t]) for b in range(6) for t in range(50) if valid[b, t]]
    assert r["transitions"] == len(mine) and r["chosen"] == sum(m[2] for m in mine)
    assert r["skill_error_mean"] == pytest.approx(np.mean([m[0] for m in mine]))
    assert r["skill_error_mean_chosen"] == pytest.approx(np.mean([m[0] for m in mine if m[2]]))
    assert r["skill_error_mean_others"] == pytest.approx(np.mean([m[0] for m in mine if not m[2]]))
    assert r["skill_error_share"] == pytest.approx(sum(m[0] for m in mine if m[2]) / sum(m[0] for m in mine))
    assert r["constraint_sum_chosen"] == pytest.approx(sum(m[1] for m in mine if m[2]))
    assert r["constraint_sum_others"] == pytest.approx(sum(m[1] for m in mine if not m[2]))
    assert axes.subset_shares(e, None, chosen, valid)["constraint_sum_others"] is None
    assert axes.subset_shares(e, c, np.zeros_like(valid), valid)["skill_error_mean_chosen"] is None


def test_the_subsets_are_the_steps_through_pi_past_a_full_turn_and_of_the_largest_error():
    rng = np.random.default_rng(6)
    rate = rng.uniform(-0.2, 0.2, size=(5, 1))  # [rad/step] a base spinning at its own rate
    unwrapped = rng.uniform(-np.pi, np.pi, size=(5, 1)) + rate * np.arange(81)
    yaw = np.angle(np.exp(1j * unwrapped))
    e, valid = rng.exponential(size=(5, 80)), np.ones((5, 80), bool)
    r = axes.error_subsets(e, None, yaw, valid)
    crossings = [t for b in range(5) for t in range(80)
                 if np.floor((unwrapped[b, t] + np.pi) / (2 * np.pi)) != np.floor((unwrapped[b, t + 1] + np.pi) / (2 * np.pi))]
    past = np.abs(unwrapped[:, 1:] - unwrapped[:, :1]) > 2 * np.pi
    assert r["through_pi"]["chosen"] == len(crossings) > 0
    assert r["past_a_full_turn"]["chosen"] == past.sum() > 0
    assert r["past_a_full_turn"]["skill_error_share"] == pytest.approx(e[past].sum() / e.sum())
    top = np.sort(e.ravel())[::-1][: int(np.ceil(axes.LARGEST * e.size))]
    assert r["largest_error"]["chosen"] == len(top)
    assert r["largest_error"]["skill_error_share"] == pytest.approx(top.sum() / e.sum())


def test_axis_skills_lie_along_each_axis_both_ways():
    z = axes.axis_skills(3, 50.0)
    np.testing.assert_allclose(z.numpy(), 40.0 * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0],
                                                           [0, 0, 1], [0, 0, -1]]))


def test_the_table_says_when_every_world_fell():
    spawn = {"column_norm": {"x": 1.0, "y": 1.0, "yaw": 0.5}, "singular_values": [1.0, 0.5], "turn_outside_moves": None,
             "wrap_turn": {"through_pi": 7.0, "through_zero": 0.1}}
    subsets = axes.error_subsets(np.ones((1, 2)), None, np.zeros((1, 3)), np.ones((1, 2), bool))
    table = axes.markdown({"probes": dict(axes.PROBES), "end_distance": None, "sensitivity": {"spawn": spawn},
                           "error_subsets": subsets, "axis_skills": []})
    assert "| spawn | 1 | 1 | 0.5 | 1, 0.5 |  | 7 | 0.1 |" in table and "| end | every world fell |" in table
    assert "| through yaw ±π | 0 of 2 | 0.0% |  | 1 |  |  |" in table


@pytest.mark.slow
def test_the_command_on_an_untrained_anymal(tmp_path, capsys):
    from csd import config as C
    from train.skill_runner import build_run

    cfg = C.TrainConfig(device="cpu", run_dir=str(tmp_path / "run"), env=C.EnvConfig(num_envs=2, episode_length=5),
                        skill=C.SkillConfig(skill_dim=3, encoder_hidden=(16,)),
                        ppo=C.PPOConfig(actor_hidden=(16,), critic_hidden=(16,)))
    build_run(cfg, tmp_path / "run").save(tmp_path / "run" / "model_0.pt")
    out = tmp_path / "new" / "axes"
    assert main(["eval", "axes", "--checkpoint", str(tmp_path / "run" / "model_0.pt"), "--device", "cpu",
                 "--skills", "4", "--out", str(out)]) == 0
    r = json.loads((out / "axes.json").read_text())
    assert r["num_envs"] == 6 and r["skills"] == 4 and r["steps"] == 5
    assert len(r["axis_skills"]) == 6
    assert all(len(r["sensitivity"][at]["singular_values"]) == 3 for at in ("spawn", "end"))
    assert all(np.isfinite(a["yaw_turned"]) for a in r["axis_skills"])
    assert all(r["error_subsets"][name]["transitions"] == 4 * 5 for name, _ in axes.SUBSETS)
    assert r["error_subsets"]["through_pi"]["constraint_sum_others"] is not None
    assert "| 40, 0, 0 |" in capsys.readouterr().out
