"""Checkpoints written by an earlier csd keep resuming and evaluating.

``tests/data/*_model_*.pt`` were written at revision fec5e1b (before the layout, env-contract and
evaluation-package redesign) by ``csd train --device cpu --num-envs 4 --iterations 1 --episode-length 20
--num-steps-per-env 8 --actor-hidden 16 16 --critic-hidden 16 16 --encoder-hidden 16 16`` (ANYmal-C) and by
``train`` on an 8-world, 12-step point mass (2 iterations of 8 steps, 16-unit networks). Never rewrite them:
they stand for the runs users trained with that version.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from train.cli import main

DATA = Path(__file__).resolve().parent / "data"


def _resumed(run: Path, iterations: int) -> None:
    assert (run / f"model_{iterations + 1}.pt").is_file()
    record = json.loads((run / "resumes.json").read_text())[-1]
    assert (record["from_iteration"], record["to_iteration"]) == (iterations, iterations + 1)


@pytest.mark.parametrize("name,iterations", [("anymal_model_1.pt", 1), ("pointmass_model_2.pt", 2)])
def test_old_checkpoint_resumes_in_its_own_env(tmp_path, name, iterations):
    ck = tmp_path / f"model_{iterations}.pt"
    shutil.copy(DATA / name, ck)
    assert main(["train", "--resume", str(ck), "--iterations", str(iterations + 1), "--device", "cpu"]) == 0
    assert (tmp_path / f"model_{iterations + 1}.pt").is_file()
    record = json.loads((tmp_path / "resumes.json").read_text())[-1]
    assert (record["from_iteration"], record["to_iteration"], record["changed"]) == (
        iterations, iterations + 1, {"iterations": [iterations, iterations + 1]})


# What these evaluations gave at revision cdfda9e (before the modules moved into csd/env and csd/learn): the
# same checkpoint, goals and physics give the same numbers.
GOAL_FINAL_ERRORS = [2.399684155576891, 1.5998784489498414]
COVERAGE_DISTANCES = [5.137937469217789, 4.740724798612628, 2.803235929846496, 2.451460623855175,
                      7.639283193037157, 6.43164040121687, 2.9930149733970826, 2.2223589027003836]


def test_old_anymal_checkpoint_evaluates_goals_as_before(tmp_path):
    out = tmp_path / "goal"
    assert main(["eval", "goal", "--checkpoint", str(DATA / "anymal_model_1.pt"), "--device", "cpu",
                 "--random-goals", "2", "--steps", "10", "--out", str(out)]) == 0
    result = json.loads((out / "goal.json").read_text())
    assert result["worlds"] == 2 and result["summary"]["success_rate"] == 0.0  # neither reaches its goal in 10 steps
    assert [g["final_error"] for g in result["goals"]] == pytest.approx(GOAL_FINAL_ERRORS, rel=1e-5)


def test_old_pointmass_checkpoint_evaluates_coverage_as_before(tmp_path):
    out = tmp_path / "coverage"
    assert main(["eval", "coverage", "--checkpoint", str(DATA / "pointmass_model_2.pt"), "--device", "cpu",
                 "--directions", "4", "--magnitudes", "2", "--out", str(out)]) == 0
    result = json.loads((out / "coverage.json").read_text())
    assert len(result["distance"]) == 8 and result["env"] == "pointmass"
    assert result["distance"] == pytest.approx(COVERAGE_DISTANCES, rel=1e-6)


def test_old_anymal_checkpoint_keeps_the_drive_and_reward_it_was_trained_with():
    from csd.config import TrainConfig, from_dict, to_dict
    from train.checkpoint import read_checkpoint, run_config

    path = DATA / "anymal_model_1.pt"
    cfg = run_config(read_checkpoint(path), path)
    old = (cfg.env.control.actuator, cfg.env.joint_vel_excess_max, cfg.env.unique_quat, cfg.skill.encoder_activation)
    assert old == ("ideal", 0.0, True, "relu")
    # A config written today names all four, so it reads back as written, legacy or not.
    new = TrainConfig()
    assert (new.env.control.actuator, new.env.joint_vel_excess_max, new.env.unique_quat,
            new.skill.encoder_activation) == ("dc", 1.0, False, "lrelu")
    assert from_dict(TrainConfig, to_dict(new), legacy=True) == new


def _pickled_globals(path: Path) -> set[str]:
    """The ``module.name`` of every class or function a torch checkpoint's pickle refers to."""
    import pickletools
    import zipfile

    with zipfile.ZipFile(path) as z:
        data = z.read(next(n for n in z.namelist() if n.endswith("/data.pkl")))
    found, strings = set(), []
    for op, arg, _ in pickletools.genops(data):
        if op.name == "GLOBAL":
            found.add(arg.replace(" ", "."))
        elif op.name == "STACK_GLOBAL":
            found.add(".".join(strings[-2:]))
        elif isinstance(arg, str):
            strings.append(arg)
    return found


@pytest.mark.parametrize("name", ["anymal_model_1.pt", "pointmass_model_2.pt", "written today"])
def test_checkpoints_name_no_module_of_the_project(tmp_path, name):
    """A checkpoint holds tensors and plain data alone, so moving or renaming a module of csd never breaks one."""
    if name == "written today":
        from csd.config import EnvConfig, PPOConfig, SkillConfig, TrainConfig
        from csd.env.pointmass import PointMassEnv
        from train.runner import train

        cfg = TrainConfig(iterations=1, device="cpu", run_dir=str(tmp_path / "run"), skill=SkillConfig(encoder_hidden=(8,)),
                          ppo=PPOConfig(actor_hidden=(8,), critic_hidden=(8,), num_steps_per_env=4),
                          env=EnvConfig(num_envs=4, episode_length=4))
        path = train(cfg, env=PointMassEnv(4, episode_length=4)) / "model_1.pt"
    else:
        path = DATA / name
    modules = {g.split(".")[0] for g in _pickled_globals(path)}
    assert modules and not modules & {"csd", "train", "kernels", "robots", "tools"}, sorted(_pickled_globals(path))
