"""`csd profile` on the CPU: every stage reported, non-negative, adding up to the total; training stages too."""

from __future__ import annotations

import json

import pytest

from csd import config as C
from tools.profile import main as profile_main
from train.cli import main

STAGES = {"actions", "pd", "solver", "contacts", "state", "rewards", "terminations", "log", "reset", "obs"}


def test_profile_json_on_cpu(tmp_path, capsys):
    out = tmp_path / "profile.json"
    assert main(["profile", "--device", "cpu", "--num-envs", "2", "--steps", "3", "--format", "json", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == report
    (p,) = report
    assert p["num_envs"] == 2
    assert set(p["stages"]) == STAGES
    assert all(s["ms_per_step"] >= 0 and s["us_per_step_per_world"] >= 0 for s in p["stages"].values())
    total = sum(s["ms_per_step"] for s in p["stages"].values())
    assert abs(total - p["total_ms_per_step"]) <= 0.1 * p["total_ms_per_step"]
    assert abs(sum(s["share"] for s in p["stages"].values()) - total / p["total_ms_per_step"]) < 1e-9
    assert p["raw_env_steps_per_s"] > 0 and p["env_steps_per_s"] > 0
    assert p["env_over_raw"] == p["env_steps_per_s"] / p["raw_env_steps_per_s"]


TRAIN_STAGES = STAGES | {"act", "check_finite", "encoder_reward", "storage", "episode_stats", "returns", "ppo_update",
                         "encoder_update", "update_other"}


def test_training_profile_on_cpu(tmp_path, capsys):
    cfg = C.TrainConfig(
        objective=C.ObjectiveConfig(encoder_epochs=2, encoder_mini_batches=2),
        ppo=C.PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=3, num_learning_epochs=2,
                        num_mini_batches=2),
    )
    config = tmp_path / "config.json"
    config.write_text(json.dumps(C.to_dict(cfg)))
    out = tmp_path / "profile.json"
    argv = ["--device", "cpu", "--num-envs", "2", "--steps", "2", "--config", str(config), "--method", "lsd",
            "--iterations", "1", "--format", "json", "--out", str(out)]
    assert profile_main(argv) == 0
    report = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == report
    (p,) = report
    assert set(p["stages"]) == STAGES  # the env part keeps its keys
    t = p["train"]
    assert t["method"] == "lsd" and t["fast_update"] and t["steps_per_iteration"] == 3
    assert set(t["stages"]) == TRAIN_STAGES
    for s in t["stages"].values():
        assert s["ms_per_iteration"] >= 0 and s["ms_per_step"] >= 0 and s["us_per_step_per_world"] >= 0
        assert s["ms_per_step"] * 3 == pytest.approx(s["ms_per_iteration"])
    total = sum(s["ms_per_iteration"] for s in t["stages"].values())
    assert abs(total - t["total_ms_per_iteration"]) <= 0.1 * t["total_ms_per_iteration"]
    assert sum(s["share"] for s in t["stages"].values()) == pytest.approx(total / t["total_ms_per_iteration"])
    assert t["train_env_steps_per_s"] > 0
    assert t["train_over_raw"] == pytest.approx(t["train_env_steps_per_s"] / p["raw_env_steps_per_s"])
    assert t["ms_per_iteration"] == pytest.approx(1e3 * 2 * 3 / t["train_env_steps_per_s"])
