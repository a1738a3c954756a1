"""The runner on the point mass: run directory, checkpoints, exact resume, refusals, faults, the PPO hook, gloo."""

from __future__ import annotations

import dataclasses
import errno
import json
import os
import signal
import socket
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from csd import config as C
from csd.env.pointmass import PointMassEnv, PointMassSettings
from csd.env.skills import SkillSampler
from train.cli import main
from csd.config import QUICK_CPU, variant_preset
from train.runner import INIT_FROM, SkillRunner, init_from, train
from train.skill_runner import build_run

EPISODE = 10
ENVS = 16
# The command line of _cfg's run (less its run directory and iterations), for `csd train` on the point mass.
FLAGS = ["--device", "cpu", "--num-envs", str(ENVS), "--episode-length", str(EPISODE), "--seed", "3",
         "--encoder-hidden", "16", "16", "--encoder-epochs", "2", "--encoder-mini-batches", "2", "--actor-hidden", "16",
         "--critic-hidden", "16", "--num-steps-per-env", str(EPISODE), "--num-learning-epochs", "2",
         "--num-mini-batches", "2"]


def _cfg(run_dir: Path, iterations: int = 4, **objective) -> C.TrainConfig:
    return C.TrainConfig(
        iterations=iterations,
        device="cpu",
        run_dir=str(run_dir),
        save_interval=2,
        seed=3,
        skill=C.SkillConfig(encoder_hidden=(16, 16)),
        objective=C.ObjectiveConfig(encoder_epochs=2, encoder_mini_batches=2, **objective),
        ppo=C.PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=EPISODE, num_learning_epochs=2,
                        num_mini_batches=2),
        env=C.EnvConfig(num_envs=ENVS, episode_length=EPISODE),
    )


def _env(skill_dim: int = 2) -> PointMassEnv:
    return PointMassEnv(ENVS, episode_length=EPISODE, skill_dim=skill_dim)


@pytest.fixture
def point_mass_cli(monkeypatch):
    """`csd train` builds a point mass of its config's size (of class ``built.env_class``) instead of the ANYmal
    env; ``built`` lists the (num_envs, episode_length, skill_dim) of each env built, ``built.configs`` the run
    config each was built for."""
    import train.skill_runner

    def build_env(cfg, device, skill_dim, kind="anymal", settings=None):
        built.append((cfg.env.num_envs, cfg.env.episode_length, cfg.skill.skill_dim))
        built.configs.append(cfg)
        return built.env_class(cfg.env.num_envs, episode_length=cfg.env.episode_length, skill_dim=cfg.skill.skill_dim)

    built = type("Built", (list,), {"env_class": PointMassEnv})()
    built.configs = []
    monkeypatch.setattr(train.skill_runner, "build_env", build_env)
    return built


def _weights(path: Path) -> dict[str, torch.Tensor]:
    saved = torch.load(path, weights_only=False)
    out = {}
    for key in ("actor_state_dict", "critic_state_dict", "encoder_state_dict", "lagrange_state_dict"):
        out |= {f"{key}.{k}": v for k, v in saved[key].items()}
    return out


def test_run_directory_holds_config_git_checkpoints_and_events(tmp_path):
    run = train(_cfg(tmp_path / "run", iterations=3), env=_env())
    assert run == tmp_path / "run"
    assert sorted(p.name for p in run.glob("model_*.pt")) == ["model_2.pt", "model_3.pt"]
    assert C.load(C.TrainConfig, run / "config.json") == _cfg(tmp_path / "run", iterations=3)
    git = json.loads((run / "git.json").read_text())
    assert set(git) == {"revision", "dirty"}
    assert list(run.glob("events.out.tfevents.*"))
    saved = torch.load(run / "model_3.pt", weights_only=False)
    assert saved["iter"] == 3 and saved["csd"]["method"] == "ours"


def test_every_iteration_logs_its_losses_at_its_own_step(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = train(_cfg(tmp_path / "run", iterations=3), env=_env())
    events = EventAccumulator(str(run))
    events.Reload()
    for key in ("Skill/encoder", "Skill/lambda", "Skill/weighted_intrinsic_reward", "Loss/surrogate",
                "Perf/steps_per_s"):
        assert [e.step for e in events.Scalars(key)] == [0, 1, 2], key
    assert len({e.value for e in events.Scalars("Skill/weighted_intrinsic_reward")}) == 3


def test_a_non_finite_encoder_update_raises_before_any_checkpoint(tmp_path, monkeypatch):
    from csd.learn.objectives import objective_class

    ours = objective_class("ours")
    loss = ours.encoder_loss

    def poisoned(self, *args):
        terms = loss(self, *args)
        return dataclasses.replace(terms, total=terms.total * float("nan"))

    monkeypatch.setattr(ours, "encoder_loss", poisoned)
    cfg = dataclasses.replace(_cfg(tmp_path / "run"), save_interval=1)
    with pytest.raises(FloatingPointError, match="encoder encoder is nan"):
        train(cfg, env=_env())
    assert not list((tmp_path / "run").glob("model_*.pt"))


def test_resume_continues_exactly(tmp_path):
    straight = train(_cfg(tmp_path / "a"), env=_env())
    first = train(_cfg(tmp_path / "b", iterations=2), env=_env())
    resumed = train(_cfg(tmp_path / "b"), resume=str(first / "model_2.pt"), env=_env())
    a, b = _weights(straight / "model_4.pt"), _weights(resumed / "model_4.pt")
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    # ... and training did move the weights, so the equality is not trivial.
    start = _weights(first / "model_2.pt")
    assert any(not torch.equal(start[k], a[k]) for k in a)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.mark.parametrize(
    "change, skill_dim, name",
    [
        ({"objective": C.ObjectiveConfig(method="lsd", encoder_epochs=2, encoder_mini_batches=2)}, 2, "method"),
        ({"skill": C.SkillConfig(skill_dim=3, encoder_hidden=(16, 16))}, 3, "skill_dim"),
        ({"skill": C.SkillConfig(encoder_hidden=(8, 8))}, 2, "encoder_hidden"),
        ({"skill": C.SkillConfig(encoder_hidden=(16, 16), skill_prior="native")}, 2, "prior"),
        ({"skill": C.SkillConfig(encoder_hidden=(16, 16), encoder_input="xy")}, 2, "encoder_input"),
        ({"objective": C.ObjectiveConfig(lipschitz="spectral", encoder_epochs=2, encoder_mini_batches=2)}, 2,
         "lipschitz"),
    ],
)
def test_mismatched_checkpoint_is_refused_by_name_and_nothing_is_overwritten(tmp_path, change, skill_dim, name):
    run = train(_cfg(tmp_path / "run", iterations=2), env=_env())
    before = _snapshot(run)
    other = dataclasses.replace(_cfg(tmp_path / "run", iterations=4), **change)
    with pytest.raises(ValueError, match=name):
        train(other, resume=str(run / "model_2.pt"), env=_env(skill_dim))
    assert _snapshot(run) == before


def test_a_checkpoint_from_before_skill_priors_resumes_and_evaluates_as_the_paper_prior(tmp_path):
    from train.evaluation.loading import load_run

    run = train(_cfg(tmp_path / "run", iterations=2), env=_env())
    old = torch.load(run / "model_2.pt", weights_only=False)
    for key in ("prior", "num_skills", "encoder_input", "lipschitz"):
        del old["csd"][key]
    for group, keys in (("skill", ("skill_prior", "num_skills", "encoder_input")),
                        ("objective", ("lipschitz", "ensemble_size", "disdain_weight", "successor_feature_rate",
                                       "diversity_l0"))):
        for key in keys:
            del old["config"][group][key]
    torch.save(old, run / "model_2.pt")
    resumed = train(_cfg(tmp_path / "run"), resume=str(run / "model_2.pt"), env=_env())
    assert torch.load(resumed / "model_4.pt", weights_only=False)["csd"]["prior"] == "paper"
    loaded = load_run(run / "model_2.pt", "cpu", 4, 5)
    assert (loaded.prior.distribution, loaded.radius) == ("disc", 50.0)
    # ... while a run of another prior is refused by name.
    native = dataclasses.replace(_cfg(tmp_path / "other"), skill=C.SkillConfig(encoder_hidden=(16, 16),
                                                                              skill_prior="native"))
    with pytest.raises(ValueError, match=r"skill\.skill_prior\): the run's 'paper', asked 'native'"):
        train(native, resume=str(run / "model_2.pt"), env=_env())


def test_fresh_run_into_a_directory_with_checkpoints_is_refused(tmp_path):
    run = train(_cfg(tmp_path / "run", iterations=2), env=_env())
    before = _snapshot(run)
    with pytest.raises(ValueError, match="already holds checkpoints"):
        train(_cfg(tmp_path / "run", iterations=2), env=_env())
    assert _snapshot(run) == before


class _PoisonedEnv(PointMassEnv):
    """Reports a non-finite successor state from the third step on."""

    def step(self, actions):
        obs, reward, done, extras = super().step(actions)
        if int(self.episode_length_buf.max()) >= 3 or bool(done.any()):
            extras["next_state"] = extras["next_state"] + float("nan")
        return obs, reward, done, extras


def test_non_finite_loss_raises_and_writes_no_checkpoint(tmp_path):
    cfg = dataclasses.replace(_cfg(tmp_path / "run"), save_interval=1)
    with pytest.raises(FloatingPointError, match="not finite|nan"):
        train(cfg, env=_PoisonedEnv(ENVS, episode_length=EPISODE))
    assert not list((tmp_path / "run").glob("model_*.pt"))


def _stopping_env(signum: int | None) -> type[PointMassEnv]:
    """A point mass that sends its own process ``signum`` during the third rollout; with ``None`` it raises
    KeyboardInterrupt inside the step instead, as a second Ctrl-C does."""

    class Stopping(PointMassEnv):
        steps = 0

        def step(self, actions):
            self.steps += 1
            if self.steps == 2 * EPISODE + 5:
                if signum is None:
                    raise KeyboardInterrupt
                os.kill(os.getpid(), signum)
            return super().step(actions)

    return Stopping


@pytest.mark.parametrize("signum, code, says", [(signal.SIGTERM, 143, "stopped by SIGTERM"),
                                                (signal.SIGINT, 130, "stopped by SIGINT"), (None, 130, "interrupted")])
def test_a_stop_signal_checkpoints_the_last_finished_iteration_and_exits_non_zero(
        tmp_path, point_mass_cli, capsys, signum, code, says):
    handlers = [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)]
    straight = train(_cfg(tmp_path / "straight", iterations=2), env=_env())
    point_mass_cli.env_class = _stopping_env(signum)
    run = tmp_path / "run"
    assert main(["train", *FLAGS, "--iterations", "4", "--save-interval", "100", "--run-dir", str(run)]) == code
    assert f"{says} after 2 iterations; checkpoint {run / 'model_2.pt'}" in capsys.readouterr().out
    assert sorted(p.name for p in run.glob("model_*")) == ["model_2.pt"]
    # The weights of two finished updates, as an uninterrupted run has them.
    a, b = _weights(straight / "model_2.pt"), _weights(run / "model_2.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)] == handlers


def test_a_failed_checkpoint_write_names_the_file_and_keeps_the_previous_one(tmp_path, point_mass_cli, monkeypatch,
                                                                          capsys):
    run = tmp_path / "run"
    assert main(["train", *FLAGS, "--iterations", "2", "--run-dir", str(run)]) == 0
    before = (run / "model_2.pt").read_bytes()

    def disk_full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", disk_full)
    capsys.readouterr()
    assert main(["train", "--resume", str(run / "model_2.pt"), "--iterations", "4"]) == 2
    err = capsys.readouterr().err
    assert f"csd: error: cannot write checkpoint {run / 'model_4.pt'}: {os.strerror(errno.ENOSPC)}" in err
    assert "Traceback" not in err
    assert (run / "model_2.pt").read_bytes() == before
    assert sorted(p.name for p in run.glob("model_*")) == ["model_2.pt"]  # no model_4.pt.tmp


def test_keep_checkpoints_keeps_the_newest(tmp_path):
    cfg = dataclasses.replace(_cfg(tmp_path / "run", iterations=5), save_interval=1, keep_checkpoints=2)
    run = train(cfg, env=_env())
    assert sorted(p.name for p in run.glob("model_*")) == ["model_4.pt", "model_5.pt"]


def test_resume_with_no_flags_continues_the_run_with_its_own_config(tmp_path, point_mass_cli, monkeypatch, capsys):
    readings = iter([0.0, 30.0, 61.0, 100.0, 110.0, 120.0])  # the first part stops after 2 iterations
    monkeypatch.setattr(SkillRunner, "clock", staticmethod(lambda: next(readings)))
    run = tmp_path / "run"
    assert main(["train", *FLAGS, "--iterations", "4", "--max-minutes", "1", "--run-dir", str(run)]) == 0
    assert "Actor Model" not in capsys.readouterr().out  # rsl-rl's description of the networks ...
    assert "Actor Model" in (run / "networks.txt").read_text()  # ... is in the run directory instead
    started = {name: (run / name).read_bytes() for name in ("config.json", "git.json")}
    assert main(["train", "--resume", str(run / "model_2.pt"), "--verbose"]) == 0
    assert "Actor Model" in capsys.readouterr().out
    first, resumed = (torch.load(run / f"model_{k}.pt", weights_only=False) for k in (2, 4))
    assert resumed["iter"] == 4 and resumed["config"] == first["config"]
    assert point_mass_cli == [(ENVS, EPISODE, 2)] * 2
    (record,) = json.loads((run / "resumes.json").read_text())
    assert record["from_iteration"] == 2 and record["to_iteration"] == 4 and record["changed"] == {}
    assert record["checkpoint"] == str(run / "model_2.pt")
    assert main(["train", "--resume", str(run / "model_4.pt")]) == 0
    assert "nothing to do: the checkpoint already has 4 of 4 iterations" in capsys.readouterr().out
    assert {name: (run / name).read_bytes() for name in started} == started
    assert len(json.loads((run / "resumes.json").read_text())) == 1


def test_iterations_0_writes_the_run_s_records_and_says_it_trained_nothing(tmp_path, point_mass_cli, capsys):
    run = tmp_path / "run"
    assert main(["train", *FLAGS, "--iterations", "0", "--run-dir", str(run)]) == 0
    assert f"nothing to train (--iterations 0): {run} holds the run's config.json, git.json and networks.txt" in \
        capsys.readouterr().out
    assert C.load(C.TrainConfig, run / "config.json").iterations == 0 and not list(run.glob("model_*.pt"))


def test_a_flag_that_changes_the_run_is_refused_on_resume_by_name(tmp_path, point_mass_cli, capsys):
    run = tmp_path / "run"
    assert main(["train", *FLAGS, "--iterations", "2", "--run-dir", str(run)]) == 0
    before = _snapshot(run)
    other = tmp_path / "other.json"
    other.write_text(json.dumps(C.to_dict(dataclasses.replace(C.load(C.TrainConfig, run / "config.json"), seed=4))))
    for flags, name in ((["--num-envs", "8"], "--num-envs (env.num_envs): the run's 16, asked 8"),
                        (["--method", "lsd"], "--method (objective.method)"), (["--seed", "4"], "--seed (seed)"),
                        (["--actor-hidden", "32"], "--actor-hidden (ppo.actor_hidden): the run's [16], asked [32]"),
                        (["--config", str(other)], "--seed (seed): the run's 3, asked 4")):
        assert main(["train", "--resume", str(run / "model_2.pt"), *flags]) == 2
        err = capsys.readouterr().err
        assert "a resumed run keeps its own config" in err and name in err, err
    assert point_mass_cli == [(ENVS, EPISODE, 2)]  # no env was built for the refused resumes
    assert _snapshot(run) == before
    # How long it runs and how it checkpoints may change, and a flag that repeats the run's value is no change.
    assert main(["train", "--resume", str(run / "model_2.pt"), "--iterations", "3", "--save-interval", "5",
                 "--max-minutes", "10", "--keep-checkpoints", "1", "--num-envs", str(ENVS)]) == 0
    assert sorted(p.name for p in run.glob("model_*")) == ["model_3.pt"]
    (record,) = json.loads((run / "resumes.json").read_text())
    assert record["changed"] == {"iterations": [2, 3], "save_interval": [100, 5], "max_minutes": [0.0, 10.0],
                                 "keep_checkpoints": [0, 1]}


def test_every_bad_checkpoint_kind_is_refused_by_name_before_the_env_is_built(tmp_path, point_mass_cli, capsys):
    from train.evaluation.export import inference_checkpoint

    good = train(_cfg(tmp_path / "run", iterations=1), env=_env()) / "model_1.pt"
    data = good.read_bytes()
    truncated, text, empty, foreign = (tmp_path / name for name in ("cut.pt", "notes.pt", "empty.pt", "foreign.pt"))
    truncated.write_bytes(data[: len(data) // 2])
    text.write_text("iteration 1: looked fine\n")
    empty.write_bytes(b"")
    torch.save({"actor_state_dict": {}}, foreign)
    slim = inference_checkpoint(good, tmp_path / "export" / "inference.pt")
    cases = [(tmp_path / "nope.pt", "checkpoint not found"), (truncated, "truncated or damaged"),
             (text, "a text file, not a torch checkpoint"), (empty, "the file is empty"),
             (foreign, "not a csd checkpoint"), (slim, "is an inference-only file")]
    for path, says in cases:
        assert main(["train", "--resume", str(path)]) == 2
        err = capsys.readouterr().err
        assert str(path) in err and says in err, err
        if path != slim:  # which evaluates as the full checkpoint does
            out = tmp_path / "eval" / "out"
            assert main(["eval", "speed", "--checkpoint", str(path), "--device", "cpu", "--out", str(out)]) == 2
            err = capsys.readouterr().err
            assert str(path) in err and says in err, err
            assert not (tmp_path / "eval").exists()  # the output folders made before the error are gone again
    assert point_mass_cli == []


def test_the_cpu_auto_device_is_a_quick_cpu_run_that_the_flags_override(tmp_path, point_mass_cli, monkeypatch,
                                                                          capsys):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    auto = FLAGS[4:]  # without --device cpu --num-envs 16
    assert FLAGS[:4] == ["--device", "cpu", "--num-envs", str(ENVS)] and QUICK_CPU["env.num_envs"] != 4
    assert main(["train", *auto, "--iterations", "1", "--run-dir", str(tmp_path / "a")]) == 0
    cfg = C.load(C.TrainConfig, tmp_path / "a" / "config.json")
    assert (cfg.env.num_envs, cfg.iterations, cfg.device) == (QUICK_CPU["env.num_envs"], 1, "cpu")
    err = capsys.readouterr().err
    assert f"no CUDA device: a quick CPU run with --num-envs {QUICK_CPU['env.num_envs']}; --iterations 1 overrides the " \
           f"quick CPU run, which sets --num-envs {QUICK_CPU['env.num_envs']} --iterations {QUICK_CPU['iterations']}" \
           in err, err
    assert main(["train", *auto, "--num-envs", "4", "--iterations", "2", "--run-dir", str(tmp_path / "b")]) == 0
    cfg = C.load(C.TrainConfig, tmp_path / "b" / "config.json")
    assert (cfg.env.num_envs, cfg.iterations) == (4, 2)
    notes = [line for line in capsys.readouterr().err.splitlines() if "quick CPU" in line]
    assert notes == ["no CUDA device: a quick CPU run; --num-envs 4, --iterations 2 override the quick CPU run, which "
                     f"sets --num-envs {QUICK_CPU['env.num_envs']} --iterations {QUICK_CPU['iterations']}"]
    # Programmatic runs keep what differs from the defaults.
    small = C.PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=4, num_learning_epochs=1)
    train(C.TrainConfig(iterations=1, run_dir=str(tmp_path / "c"), ppo=small))
    cfg = C.load(C.TrainConfig, tmp_path / "c" / "config.json")
    assert point_mass_cli[-1][0] == QUICK_CPU["env.num_envs"] and cfg.env.num_envs == QUICK_CPU["env.num_envs"]
    assert cfg.iterations == 1 and cfg.ppo == small


def test_max_minutes_stops_after_the_iteration_that_passes_it_with_a_checkpoint(tmp_path, monkeypatch, capsys):
    readings = iter([0.0, 30.0, 61.0, 200.0])  # the start, then the end of each iteration [s]
    monkeypatch.setattr(SkillRunner, "clock", staticmethod(lambda: next(readings)))
    cfg = dataclasses.replace(_cfg(tmp_path / "run", iterations=4), save_interval=100, max_minutes=1.0)
    run = train(cfg, env=_env())
    assert sorted(p.name for p in run.glob("model_*.pt")) == ["model_2.pt"]
    assert "max_minutes reached after 2 of 4 iterations" in capsys.readouterr().out
    resumed = train(dataclasses.replace(cfg, max_minutes=0.0), resume=str(run / "model_2.pt"), env=_env())
    assert torch.load(resumed / "model_4.pt", weights_only=False)["iter"] == 4


def test_variants_preset_the_papers_ablations():
    env = C.EnvConfig()
    weights = dict(zip(env.reward_terms, env.reward_weights))
    assert variant_preset(env, "full") == {"env.terminate_on_base_contact": True}
    assert variant_preset(env, "intrinsic-only") == {
        "env.reward_terms": (), "env.reward_weights": (), "env.terminate_on_base_contact": False}
    assert variant_preset(env, "termination") == {
        "env.reward_terms": (), "env.reward_weights": (), "env.terminate_on_base_contact": True}
    assert variant_preset(env, "contact-avoidance") == {
        "env.reward_terms": ("collisions",), "env.reward_weights": (weights["collisions"],),
        "env.terminate_on_base_contact": True}
    # Without the term configured, contact avoidance takes its default weight.
    bare = dataclasses.replace(env, reward_terms=("energy",), reward_weights=(7.0,))
    assert variant_preset(bare, "contact-avoidance")["env.reward_weights"] == (weights["collisions"],)
    with pytest.raises(ValueError, match="variant"):
        variant_preset(env, "everything")


@pytest.mark.parametrize("variant", ["full", "intrinsic-only", "termination", "contact-avoidance"])
def test_a_variant_fills_in_only_the_fields_not_given(variant):
    cfg = C.TrainConfig(variant=variant, device="cpu", env=C.EnvConfig(num_envs=3))
    preset = variant_preset(cfg.env, variant)
    applied = C.resolve(cfg, dict.fromkeys(("variant", "env.num_envs"), C.COMMAND_LINE)).config
    assert applied.env.num_envs == 3 and applied.overrides == ()
    for path, value in preset.items():
        assert getattr(applied.env, path.split(".")[-1]) == value, path
    # A given field that agrees with the variant is no override, and every field the variant does not set is kept.
    agreeing = C.resolve(applied, dict.fromkeys(("variant", *preset), C.COMMAND_LINE))
    assert agreeing.config == applied and agreeing.notes == ()


@pytest.mark.parametrize("variant, flags, says, overrides", [
    ("full", ["--no-terminate-on-base-contact"], "--no-terminate-on-base-contact overrides --variant full, which "
                                                 "sets --terminate-on-base-contact", ("env.terminate_on_base_contact",)),
    ("intrinsic-only", ["--terminate-on-base-contact"], "--terminate-on-base-contact overrides --variant "
     "intrinsic-only, which sets --reward-terms --reward-weights --no-terminate-on-base-contact",
     ("env.terminate_on_base_contact",)),
    ("termination", ["--reward-terms", "collisions", "--reward-weights", "2"],
     "--reward-terms collisions, --reward-weights 2.0 override --variant termination, which sets --reward-terms "
     "--reward-weights --terminate-on-base-contact", ("env.reward_terms", "env.reward_weights")),
])
def test_a_flag_that_differs_from_the_variant_wins_says_so_and_config_json_records_it(
        tmp_path, point_mass_cli, capsys, variant, flags, says, overrides):
    variant_flags = [] if variant == "full" else ["--variant", variant]  # full is the default
    assert main(["train", *FLAGS, *variant_flags, *flags, "--iterations", "1", "--run-dir", str(tmp_path / "a")]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if "--variant" in line]
    assert notes == [says]
    recorded = C.load(C.TrainConfig, tmp_path / "a" / "config.json")
    assert point_mass_cli.configs[0].env == recorded.env  # the env was built as config.json says
    assert (recorded.variant, recorded.overrides) == (variant, overrides)
    if variant == "full":
        assert recorded.env.terminate_on_base_contact is False
    # The run's config.json repeats it, override and all, and names the file for the override.
    assert main(["train", "--config", str(tmp_path / "a" / "config.json"), "--run-dir", str(tmp_path / "b")]) == 0
    notes = [line for line in capsys.readouterr().err.splitlines() if "--variant" in line]
    assert len(notes) == 1 and f"(from {tmp_path / 'a' / 'config.json'}) override" in notes[0], notes
    assert C.load(C.TrainConfig, tmp_path / "b" / "config.json") == dataclasses.replace(recorded,
                                                                                      run_dir=str(tmp_path / "b"))


def test_a_run_config_with_another_variant_runs_as_that_variant(tmp_path, point_mass_cli, capsys):
    assert main(["train", *FLAGS, "--iterations", "1", "--run-dir", str(tmp_path / "a")]) == 0
    full = C.load(C.TrainConfig, tmp_path / "a" / "config.json")
    assert full.env.reward_terms and full.env.terminate_on_base_contact and full.overrides == ()
    capsys.readouterr()
    assert main(["train", "--config", str(tmp_path / "a" / "config.json"), "--variant", "intrinsic-only",
                 "--iterations", "1", "--run-dir", str(tmp_path / "b")]) == 0
    assert "override" not in capsys.readouterr().err
    ablation = C.load(C.TrainConfig, tmp_path / "b" / "config.json")
    assert (ablation.variant, ablation.overrides) == ("intrinsic-only", ())
    assert (ablation.env.reward_terms, ablation.env.reward_weights, ablation.env.terminate_on_base_contact) == (
        (), (), False)
    assert point_mass_cli.configs[-1].env == ablation.env
    assert dataclasses.replace(ablation, variant="full", env=full.env, run_dir=full.run_dir) == full


def test_build_run_takes_a_resolved_config_that_describes_the_env_it_is_handed(tmp_path):
    cfg = _cfg(tmp_path)
    with pytest.raises(ValueError, match="resolved config"):
        build_run(dataclasses.replace(cfg, device="auto"), env=_env())
    for env, says in ((PointMassEnv(ENVS + 1, episode_length=EPISODE), f"env.num_envs {ENVS}, the env's {ENVS + 1}"),
                      (PointMassEnv(ENVS, episode_length=EPISODE + 2),
                       f"env.episode_length {EPISODE}, the env's {EPISODE + 2}")):
        with pytest.raises(ValueError, match=f"does not describe the env it is handed: {says}$"):
            build_run(cfg, env=env)
    runner = build_run(cfg, env=_env())
    assert runner.alg.objective.episode_length == EPISODE


def test_compute_returns_adds_the_intrinsic_reward_and_process_env_step_keeps_the_successor(tmp_path):
    cfg = dataclasses.replace(_cfg(tmp_path), objective=C.ObjectiveConfig(intrinsic_weight=2.5))
    env = _env()
    alg = build_run(cfg, env=env).alg
    states, skills, next_states, rewards = [], [], [], []
    with torch.inference_mode():
        obs = env.get_observations()
        for _ in range(3):
            actions = alg.act(obs)
            states.append(obs["state"].clone())
            skills.append(obs["skill"].clone())
            obs, reward, done, extras = env.step(actions)
            alg.process_env_step(obs, reward, done, extras)
            next_states.append(extras["next_state"].clone())
            rewards.append(reward.clone())
        torch.testing.assert_close(alg.storage.rewards[:3, :, 0], torch.stack(rewards))
        alg.compute_returns(obs)
        expected = [2.5 * alg.objective.intrinsic_reward(alg.encoder(n) - alg.encoder(s), z) + r
                    for s, z, n, r in zip(states, skills, next_states, rewards, strict=True)]
    torch.testing.assert_close(alg.storage.rewards[:3, :, 0], torch.stack(expected))
    torch.testing.assert_close(alg.next_states[:3], torch.stack(next_states))
    torch.testing.assert_close(alg.storage.observations["state"][:3], torch.stack(states))


# The ops that read a tensor's value back to the host (``.item()``, ``float()``, ``bool()``, ``nonzero``):
# on a GPU each is a host sync.
_SCALAR_READS = (torch.ops.aten._local_scalar_dense.default, torch.ops.aten.is_nonzero.default,
                 torch.ops.aten.nonzero.default)


def _scalar_reads(funcs: list) -> list[str]:
    return [str(f) for f in funcs if f in _SCALAR_READS]


def test_the_rollout_reads_the_device_once(anymal_runner, stage_marks, op_log):
    """``SkillRunner.learn``'s collection, on the CPU: the scalar reads that would be host syncs on a GPU, so CI
    catches one added to the rollout loop (the GPU twin in test_gpu.py raises on every synchronising call). The
    rollout's one read is its finiteness check, after the last step."""
    runner = anymal_runner("cpu")
    steps = runner.cfg["num_steps_per_env"]
    assert steps > runner.env.max_episode_length  # the rollout crosses episode ends: resets and episode logs
    runner.learn(1)  # lazily built state outside the check
    with op_log() as log:
        marks = stage_marks(runner, at=lambda: len(log.funcs)).marks
        runner.learn(1)
    returns = next(at for name, at in marks if name == "returns")
    checks = [at for name, at in marks if name == "check_finite"]
    assert len(checks) == steps + 1
    assert not _scalar_reads(log.funcs[:checks[-1]])
    assert _scalar_reads(log.funcs[checks[-1]:returns]) == ["aten.is_nonzero.default"]  # bool(finite)


def test_actions_are_drawn_from_the_policy_gaussian_without_torch_normal(tmp_path, monkeypatch):
    """torch.normal(μ, σ) reads σ ≥ 0 back to the host on every call (a sync per env step on a GPU)."""
    from csd.learn.skill_ppo import SyncFreeGaussian

    cfg = _cfg(tmp_path)
    cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, init_noise_std=0.7),
                              env=dataclasses.replace(cfg.env, num_envs=4096))
    env = PointMassEnv(4096, episode_length=EPISODE)
    alg = build_run(cfg, env=env).alg
    assert type(alg.actor.distribution) is SyncFreeGaussian
    monkeypatch.setattr(torch, "normal", lambda *a, **k: pytest.fail("sampled with torch.normal"))
    with torch.inference_mode():
        obs = env.get_observations()
        mean = alg.actor(obs)  # the deterministic output: μ
        draws = torch.stack([alg.act(obs) for _ in range(8)])
    z = (draws - mean) / 0.7
    n = z.numel()
    # N(0, 1) after standardising: mean within 5 standard errors, variance within 5 of its standard errors.
    assert abs(float(z.mean())) < 5 / n**0.5
    assert abs(float(z.var()) - 1.0) < 5 * (2 / n) ** 0.5
    assert float(z.std(dim=(0, 1)).min()) > 0.9  # every action dimension is noisy


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _FirstSkills(PointMassEnv):
    """A point mass that keeps the skills its first skill hook drew for every world."""

    def set_skill_hook(self, fn) -> None:
        super().set_skill_hook(fn)
        if not hasattr(self, "first_skills"):
            self.first_skills = self.skill.clone()


def _rank_main(rank: int, port: int, folder: str) -> None:
    """One rank of ``csd train`` under torchrun's variables, through :func:`train.runner.train`: its seed is
    ``seed + RANK`` (the initial weights differ, so the broadcast must align them)."""
    import train.runner

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE="2", RANK=str(rank),
                      LOCAL_RANK=str(rank))
    runners = []
    build = train.runner.build_run
    train.runner.build_run = lambda *a, **k: runners.append(build(*a, **k)) or runners[-1]
    env = _FirstSkills(ENVS, episode_length=EPISODE)
    train.runner.train(_cfg(Path(folder) / "run", iterations=2), env=env)
    alg = runners[0].alg
    torch.save({"actor": alg.actor.state_dict(), "critic": alg.critic.state_dict(), "encoder": alg.encoder.state_dict(),
                "log_lambda": alg.lagrange.log_lambda.detach().clone(), "first_skills": env.first_skills},
               Path(folder) / f"rank{rank}.pt")


def test_two_gloo_ranks_stay_in_sync_each_with_its_seed_and_only_rank_0_writes(tmp_path):
    mp.spawn(_rank_main, args=(_free_port(), str(tmp_path)), nprocs=2, join=True)
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt", weights_only=False) for r in (0, 1))
    for group in ("actor", "critic", "encoder"):
        for key in r0[group]:
            torch.testing.assert_close(r0[group][key], r1[group][key], msg=f"{group}.{key}")
    torch.testing.assert_close(r0["log_lambda"], r1["log_lambda"])
    seed = _cfg(tmp_path).seed
    for rank, saved in enumerate((r0, r1)):  # each rank draws the skills of its own seed, seed + rank
        z = torch.zeros(ENVS, 2)
        SkillSampler(2, 50.0, seed + rank, "cpu")(torch.ones(ENVS, dtype=torch.bool), z)
        torch.testing.assert_close(saved["first_skills"], z, msg=f"rank {rank}")
    assert sorted(p.name for p in (tmp_path / "run").glob("model_*.pt")) == ["model_2.pt"]


class _LoggingEnv(PointMassEnv):
    """A point mass whose episode log is random entries of every kind the runner reduces; ``steps`` keeps each
    step's (log, dones)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.rng = np.random.default_rng(7)
        self.steps: list[tuple[dict, torch.Tensor]] = []

    def step(self, actions):
        obs, reward, dones, extras = super().step(actions)
        rng, ended = self.rng, bool(dones.any())
        log = {f"/episode_reward/t{i}": torch.tensor(rng.normal(), dtype=torch.float32) for i in range(3)}
        if len(self.steps) % 3:  # an entry that only some steps report, as a Python float
            log["/episode/extra"] = float(rng.normal())
        if not ended:  # reported only where no world ended: nothing to average
            log["/episode/unended"] = torch.tensor(5.0)
        log["/episode/d_max"] = torch.tensor(rng.normal(), dtype=torch.float32)
        log["/episode/per_world"] = torch.tensor(rng.normal(size=4), dtype=torch.float32)
        extras["log"] = log
        self.steps.append((log, dones.clone()))
        return obs, reward, dones, extras


def _episode_means(steps: list[tuple[dict, torch.Tensor]]) -> dict[str, float]:
    """The reference reduction of one iteration's logs, entry by entry."""
    sums, counts, maxima = {}, {}, {}
    for log, dones in steps:
        ended = float((dones > 0).sum())
        for key, value in log.items():
            v = np.asarray(value, dtype=np.float32)
            if key.endswith("_max"):
                if ended:
                    maxima[key] = max(maxima.get(key, -np.inf), float(v))
            elif v.ndim == 0:
                sums[key] = sums.get(key, 0.0) + float(v) * ended
                counts[key] = counts.get(key, 0.0) + ended
            else:
                sums[key] = sums.get(key, 0.0) + float(v.sum())
                counts[key] = counts.get(key, 0.0) + v.size
    want = {k.lstrip("/"): sums[k] / counts[k] for k in sums if counts[k] > 0}
    return want | {k.lstrip("/"): v for k, v in maxima.items()}


def test_episode_means_weight_each_step_by_the_worlds_that_ended(tmp_path):
    """TensorBoard's episode scalars of each iteration against the reference reduction of the env's logs."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    env = _LoggingEnv(ENVS, episode_length=EPISODE)
    run = train(_cfg(tmp_path / "run", iterations=2), env=env)
    events = EventAccumulator(str(run))
    events.Reload()
    logged = {tag for tag in events.Tags()["scalars"] if tag.startswith("episode")}
    for it in range(2):
        want = _episode_means(env.steps[it * EPISODE : (it + 1) * EPISODE])
        assert "episode/unended" not in want and {"episode/extra", "episode/d_max", "episode/per_world"} <= set(want)
        assert logged == set(want)
        for tag, value in want.items():
            (event,) = [e for e in events.Scalars(tag) if e.step == it]
            assert event.value == pytest.approx(value, rel=1e-5, abs=1e-6), (it, tag)


def test_random_episode_start_spreads_the_anymal_worlds_resets():
    """The runner writes random start points into the counter the env's kernels read (not a rebound
    tensor), so the first time-outs come at different steps for different worlds."""
    from csd.env.anymal import AnymalEnv

    length = 12
    cfg = C.TrainConfig(device="cpu", seed=1, env=C.EnvConfig(num_envs=8, episode_length=length),
                        ppo=C.PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=4))
    env = AnymalEnv(cfg.env, device="cpu")
    runner = build_run(cfg, env=env)
    view = env.episode_length_buf
    torch.manual_seed(0)
    runner.learn(0, init_at_random_ep_len=True)
    assert env.episode_length_buf is view
    start = view.clone()
    assert start.min() >= 0 and start.max() < length and len(start.unique()) > 2
    first_timeout = torch.full((env.num_envs,), -1)
    zero = torch.zeros(env.num_envs, 12)
    for t in range(length):
        _, _, _, extras = env.step(zero)
        hit = extras["time_outs"].bool() & (first_timeout < 0)
        first_timeout[hit] = t
    # A world that started at k has its time-out after length - k steps (the robot stands: no falls).
    torch.testing.assert_close(first_timeout, (length - 1 - start).long())


def test_fresh_runs_start_at_random_points_and_exact_resumes_do_not(tmp_path, monkeypatch):
    calls = []
    original = SkillRunner.learn

    def spy(self, n, init_at_random_ep_len=False):
        calls.append(init_at_random_ep_len)
        return original(self, n, init_at_random_ep_len)

    monkeypatch.setattr(SkillRunner, "learn", spy)
    cfg = _cfg(tmp_path / "run", iterations=2)
    train(cfg, env=_env())
    train(dataclasses.replace(cfg, iterations=4), resume=str(tmp_path / "run" / "model_2.pt"), env=_env())
    train(dataclasses.replace(cfg, run_dir=str(tmp_path / "off"), random_episode_start=False), env=_env())
    assert calls == [True, False, False]


@pytest.mark.parametrize("positive", [False, True])
def test_the_ppo_reward_is_the_env_reward_plus_the_intrinsic_one_clipped_at_zero_when_asked(positive):
    """Storage rewards after ``compute_returns``: r_ext + w·r_int (+ rsl-rl's time-out bootstrap γ·V), with
    r_ext + w·r_int clipped at 0 from below under ``positive_rewards`` and the bootstrap left as it is."""
    steps, worlds, episode = 8, 4, 5  # every world times out within the rollout
    cfg = C.TrainConfig(
        seed=1, device="cpu", skill=C.SkillConfig(skill_radius=5.0, encoder_hidden=(16,)),
        objective=C.ObjectiveConfig(intrinsic_weight=0.7, positive_rewards=positive),
        ppo=C.PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=steps, gamma=0.9),
        env=C.EnvConfig(num_envs=worlds, episode_length=episode),
    )
    env = PointMassEnv(worlds, episode_length=episode, settings=PointMassSettings(action_penalty=2.0))  # penalties beyond the reward of ≤ 0.7
    alg = build_run(cfg, env=env).alg
    extrinsic, bootstrap = [], []
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            actions = alg.act(obs)
            values = alg.transition.values.squeeze(-1).clone()
            obs, rewards, dones, extras = env.step(actions)
            extrinsic.append(rewards.clone())
            bootstrap.append(0.9 * values * extras["time_outs"].float())
            alg.process_env_step(obs, rewards, dones, extras)
        alg.compute_returns(obs)
    st = alg.storage
    with torch.no_grad():
        intrinsic = alg.objective.intrinsic_reward(
            alg.objective.embed(alg.encoder, st.observations["state"].flatten(0, 1), alg.next_states.flatten(0, 1)),
            st.observations["skill"].flatten(0, 1)).view(steps, worlds).numpy()
    reward = np.stack(extrinsic) + 0.7 * intrinsic
    assert (reward < 0).any() and (reward > 0).any() and np.stack(bootstrap).any()  # both sides of 0, and time-outs
    if positive:
        reward = np.maximum(reward, 0.0)
    np.testing.assert_allclose(st.rewards.squeeze(-1).numpy(), reward + np.stack(bootstrap), rtol=1e-5, atol=1e-6)


def test_init_from_takes_the_networks_phi_and_lambda_but_not_the_optimisers_or_the_iteration(tmp_path):
    first = train(_cfg(tmp_path / "a", iterations=2), env=_env())
    cfg = dataclasses.replace(_cfg(tmp_path / "b"), ppo=dataclasses.replace(_cfg(tmp_path).ppo, entropy_coef=0.01))
    fresh = _weights_of(build_run(cfg, tmp_path / "b", _env()))
    runner = build_run(cfg, tmp_path / "b", _env())
    init_from(runner, first / "model_2.pt")
    loaded, saved = _weights_of(runner), _weights(first / "model_2.pt")
    assert loaded.keys() == saved.keys()
    for key in saved:
        assert torch.equal(loaded[key], saved[key]), key
    assert any(not torch.equal(fresh[k], saved[k]) for k in saved)  # so the equality is not trivial
    assert runner.current_learning_iteration == 0 and not runner.alg.optimizer.state
    assert not runner.alg.encoder_update.optimizer.state
    assert runner.alg.entropy_coef == 0.01 and not any(INIT_FROM[k] for k in ("optimizer", "iteration", "rng_env"))


def test_init_from_std_sets_the_action_noise_and_keeps_the_rest(tmp_path):
    first = train(_cfg(tmp_path / "a", iterations=2), env=_env())
    saved = _weights(first / "model_2.pt")
    runner = build_run(_cfg(tmp_path / "b"), tmp_path / "b", _env())
    init_from(runner, first / "model_2.pt", std=0.37)
    loaded = _weights_of(runner)
    std = "actor_state_dict.distribution.std_param"
    assert not torch.allclose(saved[std], torch.full_like(saved[std], 0.37))  # so the check below is not trivial
    torch.testing.assert_close(loaded[std], torch.full_like(saved[std], 0.37), rtol=0, atol=0)
    for key in saved.keys() - {std}:
        assert torch.equal(loaded[key], saved[key]), key


def test_init_from_std_without_a_checkpoint_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="TrainConfig.init_from_std.*needs --init-from"):
        dataclasses.replace(_cfg(tmp_path), init_from_std=0.5)
    with pytest.raises(ValueError, match="TrainConfig.init_from_std.*>= 0"):
        dataclasses.replace(_cfg(tmp_path), init_from="x.pt", init_from_std=-1.0)


def _weights_of(runner: SkillRunner) -> dict[str, torch.Tensor]:
    a = runner.alg
    parts = {"actor_state_dict": a._raw_actor, "critic_state_dict": a._raw_critic, "encoder_state_dict": a.encoder,
             "lagrange_state_dict": a.lagrange}
    return {f"{key}.{k}": v.detach().clone() for key, m in parts.items() for k, v in m.state_dict().items()}


def test_init_from_is_a_new_run_with_its_own_settings(tmp_path, point_mass_cli, capsys):
    """``--init-from``: a second stage with another entropy scale counts its own iterations, records where it
    started, and a resume of it goes on from its own checkpoint, not from the first stage's."""
    first, second = tmp_path / "first", tmp_path / "second"
    assert main(["train", *FLAGS, "--iterations", "2", "--run-dir", str(first)]) == 0
    start = str(first / "model_2.pt")
    assert main(["train", *FLAGS, "--iterations", "2", "--entropy-coef", "0.01", "--init-from", start,
                 "--run-dir", str(second)]) == 0
    saved = torch.load(second / "model_2.pt", weights_only=False)
    assert saved["iter"] == 2
    cfg = C.load(C.TrainConfig, second / "config.json")
    assert cfg.init_from == start and cfg.ppo.entropy_coef == 0.01
    assert main(["train", "--resume", str(second / "model_2.pt"), "--iterations", "3"]) == 0
    assert torch.load(second / "model_3.pt", weights_only=False)["iter"] == 3


@pytest.mark.parametrize("flags, says", [
    (["--init-from", "nowhere.pt"], "TrainConfig.init_from"),
    (["--method", "lsd"], "does not match this run: method"),
])
def test_init_from_a_missing_or_mismatched_checkpoint_is_refused_by_name(tmp_path, point_mass_cli, capsys,
                                                                        flags, says):
    first = tmp_path / "first"
    assert main(["train", *FLAGS, "--iterations", "1", "--run-dir", str(first)]) == 0
    capsys.readouterr()
    args = ["train", *FLAGS, "--iterations", "1", "--init-from", str(first / "model_1.pt"), *flags,
            "--run-dir", str(tmp_path / "second")]
    assert main(args) == 2
    assert says in capsys.readouterr().err
    assert not list((tmp_path / "second").glob("model_*.pt"))


@pytest.mark.parametrize("activation, dead", [("relu", True), ("lrelu", False)])
def test_training_says_once_when_a_relu_phi_goes_constant(tmp_path, capsys, monkeypatch, activation, dead):
    """A ReLU φ whose first layer fires on no state is constant from the first rollout on: the run says so, once.
    A leaky one is linear there, not constant."""
    from csd.learn.encoder import SkillEncoder

    built = SkillEncoder.__init__

    def never_firing(self, *args, **kwargs):
        built(self, *args, **kwargs)
        with torch.no_grad():
            self.mlp[0].bias.fill_(-1e6)

    monkeypatch.setattr(SkillEncoder, "__init__", never_firing)
    cfg = dataclasses.replace(_cfg(tmp_path / "run", iterations=3),
                              skill=C.SkillConfig(encoder_hidden=(16, 16), encoder_activation=activation))
    train(cfg, env=_env())
    out = capsys.readouterr().out
    assert out.count("φ is constant on the rollout") == (1 if dead else 0)
    assert ("iteration 0: φ is constant" in out) == dead
