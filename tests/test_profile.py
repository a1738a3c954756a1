"""`csd profile` on the CPU: every stage reported, non-negative, adding up to the total."""

from __future__ import annotations

import json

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
