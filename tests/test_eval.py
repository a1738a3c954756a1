"""``csd eval`` end to end on a briefly trained point mass (one ANYmal smoke test), and its bad-input errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from csd import config as C
from csd import metrics
from csd.env.pointmass import PointMassEnv
from csd.goal import GoalController
from train.cli import build_parser, main
from train.evaluation import cli as eval_cli
from train.evaluation.compare import CURVE_TAGS, read_curves
from train.evaluation.coverage import evaluate_coverage
from train.evaluation.goal import GOAL_MIN_DISTANCE, goal_skill_fn, random_goal_sets, read_goals
from train.evaluation.loading import CPU_MAX_WORLDS, load_run
from train.evaluation.rollouts import rollout
from train.run_dir import ITERATION_TAG, TIME_TAGS
from train.runner import train

EPISODE = 20
ITERATIONS = 3


def _tiny_config(run_dir: Path, num_envs: int, skill_dim: int = 2, iterations: int = 1) -> C.TrainConfig:
    return C.TrainConfig(
        iterations=iterations, device="cpu", run_dir=str(run_dir), save_interval=1,
        env=C.EnvConfig(num_envs=num_envs, episode_length=EPISODE),
        skill=C.SkillConfig(skill_dim=skill_dim, skill_radius=5.0, encoder_hidden=(16,)),
        ppo=C.PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=4, num_learning_epochs=1,
                        num_mini_batches=1),
        objective=C.ObjectiveConfig(encoder_epochs=1, encoder_mini_batches=1),
    )


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    """A point mass trained for a few iterations: its skills already move it, farther for a larger ‖z‖."""
    run = tmp_path_factory.mktemp("pm") / "run"
    train(_tiny_config(run, 8, iterations=ITERATIONS), env=PointMassEnv(8, episode_length=EPISODE))
    return run / f"model_{ITERATIONS}.pt"


def _images_open(folder: Path, names: list[str]) -> None:
    for name in names:
        with Image.open(folder / name) as im:
            im.load()
            assert im.size[0] > 100 and im.size[1] > 100


def test_speed(checkpoint, tmp_path, capsys):
    assert main(["eval", "speed", "--checkpoint", str(checkpoint), "--device", "cpu", "--out", str(tmp_path),
                 "--trajectories", "13", "--num-envs", "5", "--steps", "6"]) == 0
    err = capsys.readouterr().err
    assert "18/18" in err  # the progress bar went through 3 batches of 6 steps
    assert "CPU-sized defaults" not in err
    r = json.loads((tmp_path / "speed.json").read_text())
    assert r["trajectories"] == 13 and len(r["speeds"]) == 13 and r["env"] == "pointmass"
    assert sum(r["histogram"]["counts"]) == 13
    # The point mass never exceeds its speed cap (15 m/s at the defaults).
    assert max(r["speeds"]) <= 15.0 + 1e-4
    _images_open(tmp_path, ["speed.png"])


def test_speed_on_the_cpu_defaults_to_one_batch_of_trajectories(checkpoint, tmp_path, capsys):
    assert main(["eval", "speed", "--checkpoint", str(checkpoint), "--device", "cpu", "--out", str(tmp_path),
                 "--steps", "2"]) == 0
    assert json.loads((tmp_path / "speed.json").read_text())["trajectories"] == CPU_MAX_WORLDS
    assert f"CPU-sized defaults --trajectories {CPU_MAX_WORLDS}" in capsys.readouterr().err


def test_coverage(checkpoint, tmp_path):
    assert main(["eval", "coverage", "--checkpoint", str(checkpoint), "--device", "cpu", "--out", str(tmp_path),
                 "--directions", "4", "--magnitudes", "3", "--steps", "5"]) == 0
    r = json.loads((tmp_path / "coverage.json").read_text())
    skills = np.asarray(r["skills"])
    assert skills.shape == (12, 2)
    norms = np.linalg.norm(skills, axis=1)
    np.testing.assert_allclose(sorted(set(norms.round(6))), [5 / 3, 10 / 3, 5.0], rtol=1e-5)
    # A larger ‖z‖ travels farther on average over the directions.
    distance = np.asarray(r["distance"]).reshape(3, 4)  # magnitude-major
    by_magnitude = [r["distance_by_magnitude"][k] for k in sorted(r["distance_by_magnitude"], key=float)]
    np.testing.assert_allclose(by_magnitude, distance.mean(axis=1), rtol=1e-6)
    assert np.all(np.diff(by_magnitude) > 0)
    assert r["distance_max"] == pytest.approx(distance.max())
    _images_open(tmp_path, ["coverage_skills.png", "coverage_latent.png", "coverage_xy.png"])


def test_larger_skills_cover_more_cells(checkpoint, tmp_path):
    r = evaluate_coverage(load_run(checkpoint, "cpu", 16, EPISODE), tmp_path, directions=8, magnitudes=2)
    small, large = (metrics.occupied_cells(r["xy"][rows], r["valid"][rows]) for rows in (slice(0, 8), slice(8, 16)))
    assert large > small
    assert r["occupied_cells"] == metrics.occupied_cells(r["xy"], r["valid"]) >= large
    assert json.loads((tmp_path / "coverage.json").read_text())["occupied_cells"] == r["occupied_cells"]


def test_goal_sequence_from_file(checkpoint, tmp_path):
    goals = tmp_path / "goals.csv"
    goals.write_text("x,y\n1.0,0.5\n-0.5,1.0\n")
    out = tmp_path / "out"
    assert main(["eval", "goal", "--checkpoint", str(checkpoint), "--device", "cpu", "--out", str(out),
                 "--goals", str(goals), "--sequence", "--steps", "8"]) == 0
    r = json.loads((out / "goal.json").read_text())
    assert r["worlds"] == 1 and r["goals_per_world"] == 2 and r["steps"] == 8
    assert [g["goal"] for g in r["goals"]] == [[1.0, 0.5], [-0.5, 1.0]]
    # A goal succeeds when the world ends its segment inside the reach radius without a fall.
    for g in r["goals"]:
        assert g["success"] == (not g["fell"] and g["final_error"] < r["reach_radius"])
    assert r["summary"]["success_rate"] == pytest.approx(np.mean([g["success"] for g in r["goals"]]))
    assert r["summary"]["final_error_mean"] == pytest.approx(np.mean([g["final_error"] for g in r["goals"]]))
    _images_open(out, ["goal_trajectories.png", "goal_profiles.png"])


@pytest.mark.parametrize("open_loop", [False, True])
def test_goal_skills_are_z_des_of_the_current_state(checkpoint, open_loop):
    run = load_run(checkpoint, "cpu", num_envs=4, episode_length=6)
    goals = torch.tensor([[[1.0, 2.0]], [[-3.0, 0.5]], [[0.0, -1.0]], [[30.0, 30.0]]])
    controller = GoalController(run.encoder, run.position_columns, None, run.radius)
    fn, index_log = goal_skill_fn(controller, goals, 6, "time", open_loop, 0.25, run.position_columns)
    r = rollout(run, 6, fn)
    assert len(index_log) == 6
    with torch.no_grad():
        for t in range(6):
            t_ref = 0 if open_loop else t
            want = controller(torch.from_numpy(r.states[:, t_ref]), goals[:, 0]).numpy()
            np.testing.assert_allclose(r.skills[:, t], want, rtol=1e-5, atol=1e-5)
    assert np.linalg.norm(r.skills, axis=-1).max() <= run.radius * (1 + 1e-6)


def test_goal_switch_on_reach():
    goals = torch.tensor([[[0.0, 0.0], [5.0, 0.0]], [[9.0, 9.0], [5.0, 0.0]]])
    controller = GoalController(torch.nn.Linear(2, 2), (0, 2), None, 5.0)
    fn, index_log = goal_skill_fn(controller, goals, 10, "reach", False, 0.25, (0, 2))
    state = torch.zeros(2, 2)
    fn(0, state)
    fn(1, state)
    # world 0 starts on its first goal and moves on at the next step; world 1 is far from its first goal
    assert index_log[0].tolist() == [0, 0] and index_log[1].tolist() == [1, 0]


def test_export_command(checkpoint, tmp_path):
    assert main(["eval", "export", "--checkpoint", str(checkpoint), "--out", str(tmp_path)]) == 0
    info = json.loads((tmp_path / "export.json").read_text())
    assert max(info["onnx_max_abs_error"].values()) < 1e-5
    # The point mass's actions command a velocity, which the goal-tracking controller outputs.
    speed = PointMassEnv(1).max_speed
    assert info["files"]["goal_policy"]["outputs"] == {"velocity": 2}
    assert (info["target_offset"], info["target_scale"]) == ([0.0, 0.0], speed)
    for name in ("policy.onnx", "encoder.onnx", "goal_policy.onnx", "policy.pt", "encoder.pt", "goal_policy.pt"):
        assert (tmp_path / name).stat().st_size > 0
    slim = tmp_path / info["inference_checkpoint"]
    assert slim.stat().st_size < checkpoint.stat().st_size / 2
    # The inference checkpoint evaluates exactly as the full one.
    full, small = load_run(checkpoint, "cpu", 4, 10), load_run(slim, "cpu", 4, 10)
    obs = full.env.get_observations()
    torch.testing.assert_close(small.actor(obs), full.actor(obs), rtol=0, atol=0)
    state = obs["state"]
    torch.testing.assert_close(small.encoder(state), full.encoder(state), rtol=0, atol=0)


def test_compare_gives_the_numbers_of_the_single_commands(checkpoint, tmp_path):
    flags = ["--checkpoint", str(checkpoint), "--device", "cpu", "--steps", "4"]
    assert main(["eval", "speed", *flags, "--trajectories", "4", "--out", str(tmp_path / "speed")]) == 0
    assert main(["eval", "coverage", *flags, "--out", str(tmp_path / "coverage")]) == 0
    assert main(["eval", "goal", *flags, "--out", str(tmp_path / "goal")]) == 0
    speed, coverage, goal = (json.loads((tmp_path / name / f"{name}.json").read_text())
                             for name in ("speed", "coverage", "goal"))
    out = tmp_path / "compare"
    assert main(["eval", "compare", "--checkpoints", str(checkpoint), str(checkpoint), "--labels", "a", "b",
                 "--device", "cpu", "--out", str(out), "--trajectories", "4", "--steps", "4"]) == 0
    r = json.loads((out / "compare.json").read_text())
    assert list(r["table"]) == ["a", "b"] and r["columns"][0] == "speed_mean"
    want = {"speed_mean": speed["mean"], "speed_std": speed["std"], "slow_fraction": speed["fraction_below"],
            "occupied_cells": coverage["occupied_cells"], "distance_mean": coverage["distance_mean"],
            "distance_max": coverage["distance_max"], "goal_success_rate": goal["summary"]["success_rate"],
            "goal_final_error": goal["summary"]["final_error_mean"],
            "goal_overshoots": goal["summary"]["overshoots_mean"]}
    for label in ("a", "b"):
        assert {k: r["table"][label][k] for k in want} == pytest.approx(want, rel=1e-5)
        assert (out / label / "speed.json").is_file() and (out / label / "goal.json").is_file()
    assert r["speed_histograms"]["a"] == r["speed_histograms"]["b"] == metrics.speed_histogram(speed["speeds"])
    _images_open(out, ["compare.png"])


# ------------------------------------------------------------------------------------------------
# Bad input


def test_goal_takes_one_of_steps_and_goal_time_and_each_command_tells_its_out_default(checkpoint, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["eval", "goal", "--checkpoint", str(checkpoint), "--device", "cpu", "--steps", "8", "--goal-time",
                 "1", "--out", str(out)]) == 2
    assert "--steps and --goal-time both set how long each goal is tracked" in capsys.readouterr().err
    assert not out.exists()
    commands = build_parser()._subparsers._group_actions[0].choices["eval"]._subparsers._group_actions[0].choices
    for name, default in (("compare", "eval-compare"), ("curves", "eval-curves"), ("speed", "<run>/eval"),
                          ("goal", "<run>/eval"), ("export", "<run>/export")):
        text = " ".join(commands[name].format_help().split())
        assert f"output folder (default: {default})" in text, name


def test_missing_checkpoint(tmp_path, capsys):
    assert main(["eval", "speed", "--checkpoint", str(tmp_path / "nope.pt"), "--device", "cpu"]) == 2
    assert "checkpoint not found" in capsys.readouterr().err
    assert not (tmp_path / "eval").exists()  # no output folder left behind


def test_an_output_folder_that_cannot_be_written_fails_before_the_rollouts(checkpoint, tmp_path, capsys, monkeypatch):
    rolled = []
    monkeypatch.setattr(eval_cli, "open_run", lambda *a, **k: rolled.append(a))
    taken = tmp_path / "taken"
    taken.write_text("a file where the folder should go")
    for command in ("speed", "coverage", "goal"):
        assert main(["eval", command, "--checkpoint", str(checkpoint), "--device", "cpu", "--out", str(taken)]) == 2
        assert f"--out: cannot create {taken}" in capsys.readouterr().err
    assert rolled == []
    assert taken.read_text() == "a file where the folder should go"


def test_incompatible_checkpoint(checkpoint, tmp_path, capsys):
    loaded = torch.load(checkpoint, weights_only=False)
    loaded["csd"]["policy_dim"] = 99
    torch.save(loaded, tmp_path / "bad.pt")
    out = tmp_path / "new" / "out"
    assert main(["eval", "speed", "--checkpoint", str(tmp_path / "bad.pt"), "--device", "cpu", "--steps", "2",
                 "--trajectories", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "does not match" in err and "policy_dim" in err
    assert not (tmp_path / "new").exists()  # no empty output folder left behind


def test_goal_file_errors_name_the_file(checkpoint, tmp_path, capsys):
    goals = tmp_path / "goals.csv"
    goals.write_text("px,py\n1,2\n")
    assert main(["eval", "goal", "--checkpoint", str(checkpoint), "--device", "cpu", "--goals", str(goals)]) == 2
    err = capsys.readouterr().err
    assert str(goals) in err and "px,py" in err
    goals.write_text("x,y\n1,2\n3,nan\n")
    assert main(["eval", "goal", "--checkpoint", str(checkpoint), "--device", "cpu", "--goals", str(goals)]) == 2
    assert f"goal file {goals}, line 3: goals must be finite, got 3,nan" in capsys.readouterr().err
    for binary in (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff", b"x,y\n1,\x002\n"):
        goals.write_bytes(binary)
        assert main(["eval", "goal", "--checkpoint", str(checkpoint), "--device", "cpu", "--goals", str(goals)]) == 2
        assert f"goal file {goals} is not a text CSV file" in capsys.readouterr().err


def test_goal_file_with_a_byte_order_mark_is_read(tmp_path):
    goals = tmp_path / "goals.csv"
    goals.write_text("x,y,yaw\r\n1.5,-2,0.25\r\n", encoding="utf-8-sig")  # as spreadsheet programs save CSV
    assert goals.read_bytes().startswith(b"\xef\xbb\xbf")
    np.testing.assert_array_equal(read_goals(goals), [[1.5, -2.0, 0.25]])


def test_goal_file_with_yaw_needs_3d_skills(checkpoint, tmp_path, capsys):
    goals = tmp_path / "goals.csv"
    goals.write_text("x,y,yaw\n1,2,0.5\n")
    assert main(["eval", "goal", "--checkpoint", str(checkpoint), "--device", "cpu", "--goals", str(goals)]) == 2
    assert "headings need 3-D skills" in capsys.readouterr().err


def test_axes_of_a_run_without_a_heading_name_the_checkpoint(checkpoint, tmp_path, capsys):
    out = tmp_path / "new" / "axes"
    assert main(["eval", "axes", "--checkpoint", str(checkpoint), "--device", "cpu", "--steps", "2",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(checkpoint) in err and "no base orientation" in err
    assert not (tmp_path / "new").exists()


def test_record_errors_name_the_flag(checkpoint, tmp_path, capsys, monkeypatch):
    assert main(["eval", "speed", "--checkpoint", str(checkpoint), "--device", "cpu", "--trajectories", "2",
                 "--steps", "2", "--out", str(tmp_path), "--record", str(tmp_path / "r.usd")]) == 2
    assert f"--record {tmp_path / 'r.usd'}: recording needs the Newton scene" in capsys.readouterr().err
    rolled = []
    monkeypatch.setattr(eval_cli, "open_run", lambda *a, **k: rolled.append(a))
    taken = tmp_path / "taken"
    taken.write_text("a file where a folder should be")
    for record, says in ((tmp_path / "r.png", "a USD file name ends in .usd"),
                         (taken / "r.usd", f"--record: cannot create {taken}: {taken} is not a folder")):
        assert main(["eval", "coverage", "--checkpoint", str(checkpoint), "--device", "cpu", "--out",
                     str(tmp_path / "out"), "--record", str(record)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("csd: error: --record") and says in err, err
    assert rolled == [] and not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------------
# ANYmal smoke test


def _arrow_direction(outline: np.ndarray) -> float:
    """The direction [rad] of an arrow from its outline, which starts at the tip and is symmetric about the
    shaft, so its vertices' mean lies on the shaft."""
    tip = outline[0]
    dx, dy = tip - np.unique(outline, axis=0).mean(axis=0)
    return float(np.arctan2(dy, dx))


def _keep_figures(monkeypatch) -> dict[str, list[dict]]:
    """What every figure ``tools.plots`` saves from now on draws: per file name, per axis, its lines' y data
    and its arrows' directions [rad]."""
    from matplotlib.patches import FancyArrow

    from tools import plots

    figures, save = {}, plots._save

    def keep(fig, path):
        figures[Path(path).name] = [
            {"lines": [np.asarray(line.get_ydata(), dtype=float) for line in ax.get_lines()],
             "arrows": [(p.get_facecolor(), _arrow_direction(p.get_xy())) for p in ax.patches
                        if isinstance(p, FancyArrow)]}
            for ax in fig.axes]
        return save(fig, path)

    monkeypatch.setattr(plots, "_save", keep)
    return figures


@pytest.mark.slow
def test_goal_spawns_facing_the_yaw_range_asked_for(tmp_path):
    from train.skill_runner import build_run

    build_run(_tiny_config(tmp_path / "run", 4, skill_dim=3), tmp_path / "run").save(tmp_path / "run" / "model_0.pt")

    def start_yaws(*flags: str) -> tuple[np.ndarray, dict]:
        out = tmp_path / "out"
        assert main(["eval", "goal", "--checkpoint", str(tmp_path / "run" / "model_0.pt"), "--device", "cpu",
                     "--out", str(out), "--random-goals", "4", "--steps", "2", *flags]) == 0
        r = json.loads((out / "goal.json").read_text())
        return np.array([g["start_yaw"] for g in r["goals"]]), r

    yaws, r = start_yaws()
    assert r["spawn_yaw_range"] == pytest.approx(np.pi) and np.abs(yaws).max() > 0.1
    yaws, r = start_yaws("--spawn-yaw-range", "0")
    assert r["spawn_yaw_range"] == 0.0 and np.abs(yaws).max() < 1e-3
    yaws, _ = start_yaws("--spawn-yaw-range", "0.3")
    assert np.abs(yaws).max() <= 0.3 + 1e-3


def test_goal_refuses_a_spawn_yaw_for_an_env_without_a_heading(checkpoint, tmp_path, capsys):
    assert main(["eval", "goal", "--checkpoint", str(checkpoint), "--device", "cpu", "--out", str(tmp_path),
                 "--random-goals", "2", "--steps", "2", "--spawn-yaw-range", "0"]) == 2
    assert "--spawn-yaw-range" in capsys.readouterr().err


@pytest.mark.slow
def test_goal_on_anymal_with_recording(tmp_path, monkeypatch):
    from train.skill_runner import build_run

    figures = _keep_figures(monkeypatch)
    cfg = _tiny_config(tmp_path / "run", 2, skill_dim=3)
    build_run(cfg, tmp_path / "run").save(tmp_path / "run" / "model_0.pt")
    goals = tmp_path / "goals.csv"
    goals.write_text("x,y,yaw\n1.0,0.0,1.57\n0.0,-1.0,0.0\n")
    out = tmp_path / "out"
    assert main(["eval", "goal", "--checkpoint", str(tmp_path / "run" / "model_0.pt"), "--device", "cpu",
                 "--out", str(out), "--goals", str(goals), "--steps", "20", "--record", str(out / "goal.usd")]) == 0
    r = json.loads((out / "goal.json").read_text())
    assert r["env"] == "anymal" and r["worlds"] == 2 and r["steps"] == 20
    assert all(g["heading_error"] is not None for g in r["goals"])
    by_turn = r["summary"]["by_turn"]
    assert by_turn["through_pi"]["goals"] + by_turn["not_through_pi"]["goals"] == 2
    for g in r["goals"]:
        assert g["turn_through_pi"] == bool(metrics.turns_through_pi(g["start_yaw"], g["goal"][2]))
    _images_open(out, ["goal_trajectories.png", "goal_profiles.png"])
    # The profiles' third panel is each world's wrapped heading error (broken where it wraps), ending at
    # goal.json's final one.
    position, velocity, heading = figures["goal_profiles.png"]
    assert len(heading["lines"]) == 2
    for line, g in zip(heading["lines"], r["goals"]):
        drawn = line[np.isfinite(line)]
        assert np.all((drawn >= -np.pi) & (drawn < np.pi))
        assert abs(line[-1]) == pytest.approx(g["heading_error"])
        assert np.angle(np.exp(1j * (g["start_yaw"] - g["goal"][2]))) == pytest.approx(line[0], abs=1e-5)
    # The paths' figure: a red arrow per goal along its yaw, a blue one per world along its final heading.
    (paths,) = figures["goal_trajectories.png"]
    red = sorted(a for c, a in paths["arrows"] if c[:3] == (1.0, 0.0, 0.0))
    np.testing.assert_allclose(red, [0.0, 1.57], atol=1e-3)
    blue = [a for c, a in paths["arrows"] if c[:3] == (0.0, 0.0, 1.0)]
    assert len(blue) == 2
    for a, line, g in zip(blue, heading["lines"], r["goals"]):
        assert np.angle(np.exp(1j * (a - g["goal"][2]))) == pytest.approx(line[-1], abs=1e-3)
    from pxr import Usd

    stage = Usd.Stage.Open(str(out / "goal.usd"))
    assert stage.GetEndTimeCode() >= 20


@pytest.mark.slow
def test_each_evaluation_gives_its_numbers_whatever_ran_before_in_the_same_env(tmp_path):
    """Spawns are drawn by each world's reset count: an evaluation must not inherit the resets of the one before
    (``csd eval compare`` runs speed, coverage and goals in one env and must give the single commands' numbers)."""
    from train.evaluation.goal import ring_goals
    from train.evaluation.speed import evaluate_speed
    from train.skill_runner import build_run

    cfg = _tiny_config(tmp_path / "run", 2)
    build_run(cfg, tmp_path / "run").save(tmp_path / "run" / "model_0.pt")
    run = load_run(tmp_path / "run" / "model_0.pt", "cpu")
    ring = ring_goals(2, 1.0, False)[:, None]
    first = [evaluate_speed(run, tmp_path / "s1", trajectories=2, steps=6)["speeds"],
             evaluate_coverage(run, tmp_path / "c1", directions=2, magnitudes=1, steps=6)["xy"],
             _goal_final_errors(run, tmp_path / "g1", ring)]
    again = [evaluate_speed(run, tmp_path / "s2", trajectories=2, steps=6)["speeds"],
             evaluate_coverage(run, tmp_path / "c2", directions=2, magnitudes=1, steps=6)["xy"],
             _goal_final_errors(run, tmp_path / "g2", ring)]
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    # two batches of 2 worlds: the second batch's spawns must not depend on the first's time-outs
    longer = load_run(tmp_path / "run" / "model_0.pt", "cpu", episode_length=3 * EPISODE)
    xy = [evaluate_coverage(r, tmp_path / "c3", directions=2, magnitudes=2, steps=EPISODE)["xy"] for r in (run, longer)]
    np.testing.assert_array_equal(*xy)


def _goal_final_errors(run, out: Path, goals: np.ndarray) -> np.ndarray:
    from train.evaluation.goal import GoalTracking, evaluate_goal

    r = evaluate_goal(run, out, goals, GoalTracking(goal_time=6 * run.dt))
    return np.array([g["final_error"] for g in r["goals"]])


def _logged_run(run_dir: Path, pieces: list[dict[int, tuple[float, float]]]) -> C.TrainConfig:
    """A run directory with config.json and one TensorBoard event file per piece ({iteration: (mean, max)})."""
    import os
    import time

    from torch.utils.tensorboard import SummaryWriter

    cfg = C.TrainConfig(env=C.EnvConfig(num_envs=12), ppo=C.PPOConfig(num_steps_per_env=5))
    run_dir.mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps(C.to_dict(cfg)))
    for k, piece in enumerate(pieces):
        piece_dir = run_dir / f"piece{k}"
        with SummaryWriter(log_dir=str(piece_dir)) as w:
            for it, (mean, top) in piece.items():
                w.add_scalar(CURVE_TAGS[0], mean, it)
                w.add_scalar(CURVE_TAGS[1], top, it)
                for tag, seconds in zip(TIME_TAGS, (0.25, 0.5)):  # collection, learning
                    w.add_scalar(tag, seconds, it)
        (event,) = piece_dir.glob("events.out.tfevents.*")
        target = run_dir / f"{event.name}.{k}"
        event.rename(target)
        os.utime(target, (time.time() + k, time.time() + k))
    return cfg


def test_curves_read_resumed_logs_against_env_steps(tmp_path):
    rng = np.random.default_rng(3)
    first = {it: tuple(rng.uniform(0, 5, 2)) for it in range(6)}
    second = {it: tuple(rng.uniform(0, 5, 2)) for it in range(4, 9)}  # resumed from iteration 4
    cfg = _logged_run(tmp_path / "run", [first, second])
    c = read_curves(tmp_path / "run")
    merged = first | second
    np.testing.assert_array_equal(c["env_steps"], (np.arange(9) + 1) * cfg.env.num_envs * cfg.ppo.num_steps_per_env)
    np.testing.assert_allclose(c[CURVE_TAGS[0]], [merged[i][0] for i in range(9)], rtol=1e-6)
    np.testing.assert_allclose(c[CURVE_TAGS[1]], [merged[i][1] for i in range(9)], rtol=1e-6)
    np.testing.assert_allclose(c["wall_s"], 0.75 * np.arange(1, 10))  # the iterations logged twice count once


def test_curves_command(tmp_path, capsys):
    for name in ("a", "b"):
        _logged_run(tmp_path / name, [{0: (1.0, 2.0), 1: (1.5, 3.0)}])
    start, chunk = {"revision": "a" * 40, "dirty": False}, {"revision": "b" * 40, "dirty": True}
    (tmp_path / "a" / "git.json").write_text(json.dumps(start))
    (tmp_path / "a" / "resumes.json").write_text(json.dumps([{"from_iteration": 1, "git": chunk}]))
    out = tmp_path / "curves"
    assert main(["eval", "curves", "--runs", str(tmp_path / "a"), str(tmp_path / "b"), "--labels", "A", "B",
                 "--out", str(out)]) == 0
    data = json.loads((out / "curves.json").read_text())
    assert list(data) == ["A", "B"] and data["A"][CURVE_TAGS[1]] == [2.0, 3.0]
    assert data["B"]["env_steps"] == [60, 120] and data["B"]["no_episode_end"] == 0  # 12 worlds × 5 steps
    # 90 % of the final 1.5 m is first reached at the second iteration, after 2 × 0.75 s of training.
    assert data["A"]["time_to_skills"] == {"fraction": 0.9, "tag": CURVE_TAGS[0], "final": 1.5, "iteration": 1,
                                           "env_steps": 120, "wall_s": 1.5}
    # Each run's provenance: the flags of its config that differ from the defaults, its revisions, its speed.
    run = data["B"]["run"]
    assert run["command"] == "csd train --num-envs 12 --num-steps-per-env 5"
    assert run["revisions"] == [{"revision": "unknown", "dirty": None}]  # the log has no git.json
    assert run["iterations"] == 2 and run["env_steps"] == 120 and run["training_minutes"] == pytest.approx(1.5 / 60)
    assert run["env_steps_per_s"] == pytest.approx(80.0)
    assert data["A"]["run"]["revisions"] == [start, chunk]
    printed = capsys.readouterr().out
    assert "csd train --num-envs 12 --num-steps-per-env 5 at unknown: 2 iterations" in printed
    assert "at aaaaaaa, bbbbbbb (dirty): 2 iterations" in printed
    _images_open(out, ["curves.png"])


def test_curves_repeat_a_run_older_than_the_drive_the_velocity_cap_and_the_free_quaternion(tmp_path):
    _logged_run(tmp_path / "run", [{0: (1.0, 2.0)}])
    config = tmp_path / "run" / "config.json"
    data = json.loads(config.read_text())
    del data["env"]["control"]["actuator"], data["env"]["joint_vel_excess_max"], data["skill"]["encoder_activation"]
    del data["env"]["unique_quat"]
    config.write_text(json.dumps(data))
    out = tmp_path / "out"
    assert main(["eval", "curves", "--runs", str(tmp_path / "run"), "--out", str(out)]) == 0
    command = json.loads((out / "curves.json").read_text())["run"]["run"]["command"]
    assert "--actuator ideal" in command and "--joint-vel-excess-max 0.0" in command
    assert "--encoder-activation relu" in command and "--unique-quat" in command


def test_curves_summarise_each_runs_last_iterations(tmp_path, capsys):
    from torch.utils.tensorboard import SummaryWriter

    from train.evaluation.compare import SUMMARY_COLUMNS

    _logged_run(tmp_path / "run", [{it: (1.0, 2.0) for it in range(12)}])
    rng = np.random.default_rng(5)
    logged = {tag: rng.normal(size=12) for tag in SUMMARY_COLUMNS if tag not in CURVE_TAGS}
    with SummaryWriter(log_dir=str(tmp_path / "run")) as w:
        for tag, values in logged.items():
            for it, v in enumerate(values):
                if not (tag == "episode/length_mean" and it == 10):  # an iteration that did not log it
                    w.add_scalar(tag, v, it)
    out = tmp_path / "out"
    assert main(["eval", "curves", "--runs", str(tmp_path / "run"), "--last", "4", "--out", str(out)]) == 0
    summary = json.loads((out / "curves.json").read_text())["run"]["summary"]
    expected = {tag: float(v[-4:].mean()) for tag, v in logged.items()}
    expected["episode/length_mean"] = float(logged["episode/length_mean"][[7, 8, 9, 11]].mean())
    expected["episode/distance_mean"] = 1.0
    for tag, value in expected.items():
        assert summary[tag] == pytest.approx(value, rel=1e-5), tag
    table = (out / "curves.md").read_text().splitlines()
    assert table[0].startswith("| run | iterations | " + SUMMARY_COLUMNS["episode/length_mean"])
    assert table[2].startswith("| run | 12 | ") and f"{expected['Skill/skill_error']:.3g}" in table[2]
    assert table[2] in capsys.readouterr().out
    assert main(["eval", "curves", "--runs", str(tmp_path / "run"), "--last", "0", "--out", str(out)]) == 2


def test_curves_name_a_broken_run_record(tmp_path, capsys):
    _logged_run(tmp_path / "run", [{0: (1.0, 2.0)}])
    (tmp_path / "run" / "resumes.json").write_text("[{")
    assert main(["eval", "curves", "--runs", str(tmp_path / "run"), "--out", str(tmp_path / "out")]) == 2
    assert "resumes.json cannot be read as JSON" in capsys.readouterr().err


def test_curves_of_a_folder_without_a_log(tmp_path, capsys):
    _logged_run(tmp_path / "run", [])
    assert main(["eval", "curves", "--runs", str(tmp_path / "run")]) == 2
    assert "no TensorBoard event file" in capsys.readouterr().err


def test_curves_count_the_iterations_in_which_no_episode_ended(tmp_path, capsys):
    run = tmp_path / "run"
    cfg = dataclasses.replace(_tiny_config(run, 4), random_episode_start=False)
    train(cfg, env=PointMassEnv(4, episode_length=EPISODE))  # one iteration of 4 steps: no episode ends
    assert main(["eval", "curves", "--runs", str(run), "--out", str(tmp_path / "none")]) == 2
    assert f"{run}: no episode ended in its 1 logged iterations" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(log_dir=str(run)) as w:  # a resumed part in which episodes end in iteration 2 only
        for it in (1, 2, 3):
            w.add_scalar(ITERATION_TAG, 1.0, it)
        w.add_scalar(CURVE_TAGS[0], 0.5, 2)
        w.add_scalar(CURVE_TAGS[1], 0.75, 2)
    c = read_curves(run)
    assert len(c["env_steps"]) == 4 and c["no_episode_end"] == 3
    np.testing.assert_array_equal(c[CURVE_TAGS[0]], [np.nan, np.nan, 0.5, np.nan])
    assert main(["eval", "curves", "--runs", str(run), "--out", str(tmp_path / "c")]) == 0
    written = json.loads((tmp_path / "c" / "curves.json").read_text())[run.name]
    assert written["no_episode_end"] == 3 and written[CURVE_TAGS[0]] == [None, None, 0.5, None]


def test_export_says_which_packages_to_install(checkpoint, tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import onnxruntime fails, as without the package
    assert main(["eval", "export", "--checkpoint", str(checkpoint), "--out", str(tmp_path / "x")]) == 2
    assert "needs the package onnxruntime: pip install onnxruntime" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_random_goals_are_uniform_by_area_within_the_extent():
    g = random_goal_sets(4000, 2, 3.0, True, seed=1)
    assert g.shape == (4000, 2, 3)
    r = np.linalg.norm(g[..., :2], axis=-1)
    assert r.min() >= GOAL_MIN_DISTANCE - 1e-6 and r.max() <= 3.0 + 1e-6
    # Uniform by area: P(r < ρ) = (ρ² − r0²) / (R² − r0²); at the area median that is 1/2.
    median = np.sqrt((GOAL_MIN_DISTANCE**2 + 9.0) / 2)
    assert abs((r < median).mean() - 0.5) < 0.02
    assert np.abs(g[..., 2]).max() <= np.pi and abs(np.mean(g[..., 2] > 0) - 0.5) < 0.02
    assert random_goal_sets(3, 1, 3.0, False, seed=1).shape == (3, 1, 2)
    with pytest.raises(ValueError, match="goal-extent"):
        random_goal_sets(3, 1, 0.4, False, seed=1)


def test_curves_of_runs_with_one_folder_name_need_labels(tmp_path, capsys):
    for parent in ("x", "y"):
        _logged_run(tmp_path / parent / "run", [{0: (1.0, 2.0)}])
    assert main(["eval", "curves", "--runs", str(tmp_path / "x" / "run"), str(tmp_path / "y" / "run"),
                 "--out", str(tmp_path / "c")]) == 2
    assert "--labels must be distinct" in capsys.readouterr().err


def test_goal_and_coverage_on_a_constant_phi_say_so(checkpoint, tmp_path, capsys):
    """A checkpoint whose φ no longer reads the state (its first layer's weights 0, as a ReLU layer dead on every
    state leaves it) tracks no goal, z being 0 throughout, and its skills move φ nowhere: both evaluations say so."""
    dead = tmp_path / "dead.pt"
    loaded = torch.load(checkpoint, map_location="cpu", weights_only=False)
    loaded["encoder_state_dict"]["mlp.0.weight"].zero_()
    torch.save(loaded, dead)
    for path, constant in ((checkpoint, False), (dead, True)):
        out = tmp_path / path.stem
        assert main(["eval", "goal", "--checkpoint", str(path), "--device", "cpu", "--out", str(out),
                     "--random-goals", "3", "--steps", "5"]) == 0
        assert json.loads((out / "goal.json").read_text())["constant_latent"] == constant
        assert ("was given no goal" in capsys.readouterr().err) == constant
        assert main(["eval", "coverage", "--checkpoint", str(path), "--device", "cpu", "--out", str(out),
                     "--directions", "4", "--magnitudes", "1", "--steps", "5"]) == 0
        assert ("no skill moved φ" in capsys.readouterr().err) == constant


def test_each_goal_gets_three_episodes_closed_loop_and_one_open_loop_unless_a_time_is_given():
    from train.evaluation.goal import CLOSED_LOOP_EPISODES, goal_steps

    assert CLOSED_LOOP_EPISODES == 3
    assert goal_steps(300, open_loop=False) == 900
    assert goal_steps(300, open_loop=True) == 300
    assert goal_steps(300, False, goal_time=2.0, dt=0.02) == goal_steps(300, True, goal_time=2.0, dt=0.02) == 100
    assert goal_steps(300, False, goal_time=0.001, dt=0.02) == 1


@pytest.mark.slow
def test_without_a_checkpoint_eval_goal_walks_the_shipped_policy_to_its_goals(tmp_path, monkeypatch, capsys):
    from csd.policies import SHIPPED, SHIPPED_EVAL, SHIPPED_FILE

    assert build_parser().parse_args(["eval", "goal"]).checkpoint == SHIPPED
    monkeypatch.chdir(tmp_path)
    assert main(["eval", "goal", "--device", "cpu", "--ring", "4"]) == 0
    assert "goal: success" in capsys.readouterr().out
    r = json.loads((tmp_path / SHIPPED_EVAL / "goal.json").read_text())
    assert Path(r["checkpoint"]) == SHIPPED_FILE
    assert r["steps_per_goal"] == 3 * 300  # three training episodes closed loop
    # The shipping bar (docs/RESULTS.md): within 0.25 m of at least 60 % of its goals, none of them fallen.
    assert r["summary"]["success_rate"] >= 0.6 and r["summary"]["fall_fraction"] == 0
