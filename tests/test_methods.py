"""The comparison methods end to end: ``csd train --method ase|cassi|dominic`` on the CPU ANYmal env writes a
checkpoint and resumes it, ``csd eval`` speed, coverage and compare read them, and goal tracking refuses them."""

from __future__ import annotations

import json

import pytest
import torch

from kernels.observations import POLICY_DIM
from train.cli import main

TINY = ["--device", "cpu", "--num-envs", "4", "--episode-length", "6", "--num-steps-per-env", "3",
        "--num-learning-epochs", "1", "--num-mini-batches", "1", "--encoder-epochs", "1", "--encoder-mini-batches", "1",
        "--actor-hidden", "16", "--critic-hidden", "16", "--encoder-hidden", "16"]
METHODS = {"ase": ["--encoder-input", "xy"], "cassi": ["--ensemble-size", "2", "--num-skills", "3"],
           "dominic": ["--encoder-input", "velocity"]}


@pytest.mark.slow
def test_comparison_methods_train_resume_and_evaluate_on_the_anymal_env(tmp_path, capsys):
    checkpoints = {}
    for method, extra in METHODS.items():
        run = tmp_path / method
        argv = ["train", "--method", method, *TINY, *extra, "--run-dir", str(run)]
        assert main([*argv, "--iterations", "1"]) == 0
        assert main([*argv, "--iterations", "2", "--resume", str(run / "model_1.pt")]) == 0
        saved = torch.load(run / "model_2.pt", weights_only=False)
        assert saved["iter"] == 2 and saved["csd"]["method"] == method and saved["csd"]["prior"] == "native"
        checkpoints[method] = run / "model_2.pt"
    # CASSI's policy sees its 3 one-hot skills after the proprioception.
    assert _policy_width(checkpoints["cassi"]) == POLICY_DIM + 3

    out = tmp_path / "compare"
    assert main(["eval", "compare", "--checkpoints", *map(str, checkpoints.values()), "--labels", *checkpoints,
                 "--device", "cpu", "--out", str(out), "--trajectories", "3", "--steps", "4", "--num-envs", "4",
                 "--xy"]) == 0
    table = json.loads((out / "compare.json").read_text())["table"]
    for method in METHODS:
        assert table[method]["method"] == method and table[method]["goal_success_rate"] is None
        coverage = json.loads((out / method / "coverage.json").read_text())
        assert coverage["latent_displacement"] is None and len(coverage["distance"]) == 80
    assert (out / "compare_xy.png").is_file() and not (out / "cassi" / "coverage_latent.png").exists()

    assert main(["eval", "speed", "--checkpoint", str(checkpoints["dominic"]), "--device", "cpu", "--out",
                 str(tmp_path / "speed"), "--trajectories", "5", "--steps", "4", "--num-envs", "5"]) == 0
    speed = json.loads((tmp_path / "speed" / "speed.json").read_text())
    assert speed["skill_distribution"] == "categorical" and len(speed["speeds"]) == 5

    capsys.readouterr()
    assert main(["eval", "goal", "--checkpoint", str(checkpoints["cassi"]), "--device", "cpu",
                 "--out", str(tmp_path / "goal")]) == 2
    assert "cassi run, whose discrete skills give no latent space" in capsys.readouterr().err
    assert not (tmp_path / "goal").exists()
    assert main(["eval", "export", "--checkpoint", str(checkpoints["ase"]), "--out", str(tmp_path / "export")]) == 2
    assert "ase run, whose encoder of transitions" in capsys.readouterr().err
    assert not (tmp_path / "export").exists()


def _policy_width(checkpoint) -> int:
    """The policy's input width in a checkpoint."""
    actor = torch.load(checkpoint, weights_only=False)["actor_state_dict"]
    return next(v.shape[1] for k, v in actor.items() if k.endswith("weight"))


def test_compare_xy_draws_every_run_on_one_shared_scale(tmp_path, capsys):
    from csd import config as C
    from csd.env.pointmass import PointMassEnv
    from train.runner import train

    checkpoints = []
    for method in ("lsd", "cassi"):
        cfg = C.TrainConfig(iterations=1, device="cpu", run_dir=str(tmp_path / method), save_interval=1,
                            skill=C.SkillConfig(skill_radius=5.0, encoder_hidden=(8,), num_skills=4),
                            objective=C.ObjectiveConfig(method=method, encoder_epochs=1, encoder_mini_batches=1,
                                                        ensemble_size=2),
                            ppo=C.PPOConfig(actor_hidden=(8,), critic_hidden=(8,), num_steps_per_env=4,
                                            num_learning_epochs=1, num_mini_batches=1),
                            env=C.EnvConfig(num_envs=4, episode_length=6))
        train(cfg, env=PointMassEnv(4, episode_length=6, skill_dim=4 if method == "cassi" else 2))
        checkpoints.append(str(tmp_path / method / "model_1.pt"))

    def compare(out: str, *extent: str) -> int:
        return main(["eval", "compare", "--checkpoints", *checkpoints, "--labels", "lsd", "cassi", "--device", "cpu",
                     "--num-envs", "8", "--steps", "6", "--trajectories", "4", "--xy", *extent,
                     "--out", str(tmp_path / out)])

    assert compare("compare") == 0
    result = json.loads((tmp_path / "compare" / "compare.json").read_text())
    farthest = max(result["table"][label]["distance_max"] for label in ("lsd", "cassi"))
    # The shared scale, in whole metres, holds the farthest any run went from the origin, where every run starts.
    assert result["xy_extent"] >= farthest and result["xy_extent"] == int(result["xy_extent"])
    assert (tmp_path / "compare" / "compare_xy.png").is_file()
    assert compare("fixed", "--xy-extent", "7.5") == 0
    assert json.loads((tmp_path / "fixed" / "compare.json").read_text())["xy_extent"] == 7.5
    capsys.readouterr()
    assert compare("bad", "--xy-extent", "0") == 2
    assert "--xy-extent" in capsys.readouterr().err


def test_discrete_skills_get_one_colour_each():
    import numpy as np

    from tools.plots import skill_colors

    z = np.eye(6)[[0, 3, 3, 5, 0]]
    colors = skill_colors(z, 1.0, discrete=True)
    assert np.array_equal(colors[1], colors[2]) and np.array_equal(colors[0], colors[4])
    assert len({tuple(c) for c in colors}) == 3
