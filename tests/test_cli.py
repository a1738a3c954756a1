"""The `csd` command line: scene authoring and description, and bad input."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from train.cli import main

ROBOTS = Path(__file__).resolve().parent.parent / "robots"


def test_scene_author_writes_the_committed_usd(tmp_path, capsys):
    assert main(["scene", "author", "--out", str(tmp_path)]) == 0
    written = sorted(p.name for p in tmp_path.iterdir())
    assert written == ["anymal_c.usda", "anymal_c_scene.usda"]
    for name in written:
        assert (tmp_path / name).read_text() == (ROBOTS / name).read_text()
    assert "wrote" in capsys.readouterr().out


def test_scene_info_describes_the_loaded_robot(capsys):
    assert main(["scene", "info", "--worlds", "2"]) == 0
    out = capsys.readouterr().out
    assert "total mass 52.13485 kg" in out
    assert "2 world(s)" in out
    assert "LF_HAA" in out and "RH_KFE" in out


def test_unknown_robot_and_missing_usd_are_clear_errors(tmp_path, capsys):
    assert main(["scene", "author", "--robot", "spot", "--out", str(tmp_path)]) == 2
    assert "spot" in capsys.readouterr().err
    missing = tmp_path / "nowhere.usda"
    assert main(["scene", "info", "--usd", str(missing)]) == 2
    assert "nowhere.usda" in capsys.readouterr().err
    assert main(["scene", "info", "--worlds", "0"]) == 2
    assert "world_count" in capsys.readouterr().err


def test_csd_train_on_the_anymal_env_writes_a_loadable_checkpoint(tmp_path, capsys):
    import json

    import torch

    from csd.config import TrainConfig, from_dict
    from train.skill_runner import build_run

    run = tmp_path / "run"
    argv = ["train", "--device", "cpu", "--num-envs", "8", "--iterations", "2", "--run-dir", str(run),
            "--num-steps-per-env", "8", "--num-learning-epochs", "2", "--encoder-epochs", "2", "--actor-hidden", "16",
            "--critic-hidden", "16", "--encoder-hidden", "16"]
    assert main(argv) == 0
    cfg = from_dict(TrainConfig, json.loads((run / "config.json").read_text()))
    assert cfg.env.num_envs == 8 and cfg.iterations == 2
    assert json.loads((run / "git.json").read_text())["revision"]
    ckpt = run / "model_2.pt"
    assert ckpt.is_file()
    runner = build_run(cfg)
    runner.load(ckpt)
    assert runner.current_learning_iteration == 2
    saved = torch.load(ckpt, weights_only=False)
    for key, value in runner.alg.encoder.state_dict().items():
        assert torch.equal(value, saved["encoder_state_dict"][key])
    # a second fresh run into the same directory is refused and overwrites nothing
    before = ckpt.read_bytes()
    assert main(argv) == 2
    assert "already holds checkpoints" in capsys.readouterr().err
    assert ckpt.read_bytes() == before


def test_a_device_this_machine_lacks_and_other_bad_flags_fail_before_any_work(tmp_path, capsys, monkeypatch):
    import train.skill_runner
    from csd.checks import check_device

    assert check_device("cpu") == "cpu"
    beyond = f"cuda:{torch.cuda.device_count()}"  # one past the last CUDA device, or the first where none
    for bad, says in (("gpu", "not a device"), ("cuda:x", "not a device"), (beyond, "CUDA device")):
        with pytest.raises(ValueError, match=f"TrainConfig.device: '{bad}'.*{says}"):
            check_device(bad, "TrainConfig.device")
    run_dir = tmp_path / "run"
    assert main(["train", "--device", beyond, "--iterations", "1", "--run-dir", str(run_dir)]) == 2
    assert f"TrainConfig.device: '{beyond}'" in capsys.readouterr().err
    assert not run_dir.exists()
    taken = tmp_path / "taken"
    taken.write_text("kept")
    monkeypatch.setattr(train.skill_runner, "build_env", lambda *a: pytest.fail("the env was built before the run directory was checked"))
    assert main(["train", "--device", "cpu", "--iterations", "1", "--run-dir", str(taken / "run")]) == 2
    assert f"TrainConfig.run_dir: cannot create {taken / 'run'}: {taken} is not a folder" in capsys.readouterr().err
    assert taken.read_text() == "kept"
    for argv, flag in ((["--device", beyond], "--device"), (["--device", "cpu", "--steps", "0"], "--steps"),
                       (["--device", "cpu", "--num-envs", "2", "0"], "--num-envs"),
                       (["--device", "cpu", "--out", str(tmp_path)], "--out")):
        assert main(["profile", "--num-envs", "2", "--steps", "1", *argv]) == 2
        assert capsys.readouterr().err.startswith(f"csd: error: {flag}:")
    assert main(["scene", "info", "--device", "gpu"]) == 2
    assert "--device: 'gpu'" in capsys.readouterr().err
    assert main(["eval", "speed", "--checkpoint", str(tmp_path / "model_1.pt"), "--device", "gpu"]) == 2
    assert "--device: 'gpu'" in capsys.readouterr().err
