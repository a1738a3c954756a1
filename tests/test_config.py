"""Config dataclasses and the command line generated from them."""

from __future__ import annotations

import argparse
import dataclasses
import json
import typing

import pytest
import torch
from rsl_rl.modules.distribution import GaussianDistribution
from torch.distributions import Normal

from csd import config as C
from kernels.layout import NUM_JOINTS
from train.cli import build_parser


def _parse(argv: list[str]) -> C.TrainConfig:
    args = build_parser().parse_args(["train", *argv])
    base = C.load(C.TrainConfig, args.config) if args.config else None
    return C.from_args(C.TrainConfig, args, base)


def test_defaults_are_the_papers():
    cfg = C.TrainConfig()
    assert cfg.env.episode_length == 300
    assert cfg.env.control.substeps * cfg.env.control.sim_dt == pytest.approx(0.02)
    assert cfg.skill.skill_radius == 50.0 and cfg.skill.skill_dim == 2
    assert cfg.objective.lambda_init == 30.0 and cfg.objective.lambda_lr == 1e-4 and cfg.objective.slack == 1e-6
    assert cfg.objective.encoder_lr == 5e-3 and cfg.objective.smooth_l1_beta == 5.0
    assert (cfg.ppo.num_steps_per_env, cfg.ppo.num_learning_epochs, cfg.ppo.num_mini_batches) == (24, 15, 4)
    assert cfg.ppo.desired_kl == 8e-3


def test_the_entropy_default_is_the_papers_skrl_scale_on_rsl_rls_sum():
    """The paper's 0.1 scales skrl's entropy, a mean over the (batch, action) entries; rsl-rl's coefficient scales
    its distribution's entropy, summed over the actions: the default gives the same bonus for any std."""
    gen = torch.Generator().manual_seed(4)
    dist = GaussianDistribution(NUM_JOINTS)
    with torch.no_grad():
        dist.std_param.copy_(torch.rand(NUM_JOINTS, generator=gen) * 5 + 0.05)
    dist.update(torch.randn(7, NUM_JOINTS, generator=gen))
    skrl = 0.1 * Normal(dist.mean, dist.std).entropy().mean()
    assert (C.PPOConfig().entropy_coef * dist.entropy.mean()).item() == pytest.approx(skrl.item(), rel=1e-6)


def test_flags_are_kebab_case_leaf_names_and_override():
    flags = ["--method", "lsd", "--skill-dim", "3", "--num-envs", "64", "--kp", "55.5", "--actor-hidden", "64", "32",
             "--variant", "intrinsic-only", "--no-terminate-on-base-contact", "--seed", "7"]
    cfg = _parse(flags)
    assert cfg.objective.method == "lsd"
    assert cfg.skill.skill_dim == 3
    assert cfg.env.num_envs == 64
    assert cfg.env.control.kp == 55.5
    assert cfg.ppo.actor_hidden == (64, 32)
    assert cfg.env.terminate_on_base_contact is False
    assert cfg.seed == 7
    # untouched fields keep their defaults
    assert cfg.ppo.critic_hidden == C.PPOConfig().critic_hidden
    # ... and what training runs keeps every flag given.
    given = dict.fromkeys(C.given_fields(C.TrainConfig, build_parser().parse_args(["train", *flags])), C.COMMAND_LINE)
    # --kp overrides the robot's own gain, and the record says so.
    assert C.resolve(dataclasses.replace(cfg, device="cpu"), given).config == dataclasses.replace(
        cfg, device="cpu", env=dataclasses.replace(cfg.env, reward_terms=(), reward_weights=()),
        overrides=("env.control.kp",))


def test_help_shows_each_flag_by_its_own_name():
    train = build_parser()._subparsers._group_actions[0].choices["train"]
    text = train.format_help()
    assert "--kp KP " in text and "--actor-hidden ACTOR_HIDDEN [ACTOR_HIDDEN ...]" in text
    assert "__" not in text


def test_command_line_gives_the_config_back():
    cfg = C.TrainConfig(
        iterations=42, max_minutes=2.5, run_dir="runs/a b",
        env=C.EnvConfig(num_envs=64, terminate_on_base_contact=False, joint_vel_excess_max=1.0,
                        reward_terms=("energy", "collisions"), reward_weights=(0.5, 3.0),
                        control=C.ControlConfig(kp=90.0)),
        skill=C.SkillConfig(skill_dim=3, encoder_input="xy"),
        objective=C.ObjectiveConfig(method="metra", positive_rewards=True),
        ppo=C.PPOConfig(actor_hidden=(64, 32), entropy_coef=0.01),
    )
    flags = C.command_line(cfg)
    assert "--no-terminate-on-base-contact" in flags and "--positive-rewards" in flags
    assert flags[flags.index("--actor-hidden") + 1:flags.index("--actor-hidden") + 3] == ["64", "32"]
    assert _parse(flags) == cfg
    assert C.command_line(C.TrainConfig()) == []
    lsd = C.TrainConfig(objective=C.ObjectiveConfig(method="lsd"), iterations=42)
    relative = C.command_line(cfg, base=lsd)
    assert "--iterations" not in relative and "--method" in relative
    assert C.from_args(C.TrainConfig, build_parser().parse_args(["train", *relative]), lsd) == cfg
    with pytest.raises(ValueError, match="env.reward_terms is empty"):
        C.command_line(C.TrainConfig(env=C.EnvConfig(reward_terms=(), reward_weights=())))


def test_config_file_is_a_base_that_flags_override(tmp_path):
    path = tmp_path / "config.json"
    data = C.to_dict(C.TrainConfig(env=C.EnvConfig(num_envs=32), iterations=5))
    path.write_text(json.dumps(data))
    cfg = _parse(["--config", str(path), "--iterations", "9"])
    assert cfg.env.num_envs == 32 and cfg.iterations == 9
    assert C.from_dict(C.TrainConfig, C.to_dict(cfg)) == cfg


@dataclasses.dataclass(frozen=True)
class Inner:
    seed: int = 0


@dataclasses.dataclass(frozen=True)
class Outer:
    seed: int = 0
    inner: Inner = dataclasses.field(default_factory=Inner)


def test_leaf_names_are_unique_across_the_tree():
    parser = argparse.ArgumentParser()
    C.add_arguments(parser, C.TrainConfig)  # raises on a collision

    with pytest.raises(TypeError, match="inner.seed collides with seed"):
        C.add_arguments(argparse.ArgumentParser(), Outer)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: C.ControlConfig(substeps=0), "ControlConfig.substeps"),
        (lambda: C.ControlConfig(kp=-1.0), "ControlConfig.kp"),
        (lambda: C.ControlConfig(kd=-0.1), "ControlConfig.kd"),
        (lambda: C.EnvConfig(reward_terms=("collisions", "flying"), reward_weights=(1.0, 1.0)), "EnvConfig.reward_terms"),
        (lambda: C.EnvConfig(reward_weights=(1.0,)), "EnvConfig.reward_weights"),
        (lambda: C.EnvConfig(num_envs=0), "EnvConfig.num_envs"),
        (lambda: C.SceneConfig(contact_gap=-0.01), "SceneConfig.contact_gap"),
        (lambda: C.SceneConfig(constraint_capacity=-1), "SceneConfig.constraint_capacity"),
        (lambda: C.SkillConfig(skill_dim=4), "SkillConfig.skill_dim"),
        (lambda: C.ObjectiveConfig(method="diayn"), "ObjectiveConfig.method"),
        (lambda: C.TrainConfig(variant="none"), "TrainConfig.variant"),
        (lambda: C.SceneConfig(cone="round"), "SceneConfig.cone"),
        (lambda: C.PPOConfig(actor_hidden=(512, -1)), "PPOConfig.actor_hidden"),
        (lambda: C.PPOConfig(critic_hidden=()), "PPOConfig.critic_hidden"),
        (lambda: C.PPOConfig(learning_rate=0.0), "PPOConfig.learning_rate"),
        (lambda: C.PPOConfig(lam=1.5), "PPOConfig.lam"),
        (lambda: C.PPOConfig(entropy_coef=-0.1), "PPOConfig.entropy_coef"),
        (lambda: C.SkillConfig(encoder_hidden=()), "SkillConfig.encoder_hidden"),
        (lambda: C.EnvConfig(spawn_height=0.0), "EnvConfig.spawn_height"),
        (lambda: C.EnvConfig(joint_noise=-0.1), "EnvConfig.joint_noise"),
    ],
)
def test_bad_values_name_the_field(make, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()


def test_bad_files_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.json"):
        C.load(C.TrainConfig, tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json"):
        C.load(C.TrainConfig, bad)
    unknown = tmp_path / "unknown.json"
    unknown.write_text(json.dumps({"env": {"num_worlds": 3}}))
    with pytest.raises(ValueError, match=r"unknown\.json\.env: unknown key\(s\) \['num_worlds'\]"):
        C.load(C.TrainConfig, unknown)


def test_cli_rejects_unknown_choices(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--method", "diayn"])
    assert "invalid choice" in capsys.readouterr().err


def _wrong_type(value):
    """A JSON value of another type than ``value`` (a default of the config tree)."""
    if isinstance(value, bool):
        return 1
    if isinstance(value, (int, float)):
        return "many"
    if isinstance(value, str):
        return 3
    return "0, 1"  # a string where a list belongs


def _leaf_paths(data: dict, prefix: tuple[str, ...] = ()):
    for key, value in data.items():
        if isinstance(value, dict):
            yield from _leaf_paths(value, (*prefix, key))
        else:
            yield (*prefix, key), value


def test_every_leaf_of_the_wrong_type_is_refused_by_name(tmp_path):
    defaults = C.to_dict(C.TrainConfig())
    owners = {path: cls for path, _, cls in _owned_leaves(C.TrainConfig)}
    paths = list(_leaf_paths(defaults))
    assert len(paths) == len(owners) > 40
    for path, value in paths:
        data = json.loads(json.dumps(defaults))
        node = data
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = _wrong_type(value)
        with pytest.raises(ValueError, match=rf"^{owners[path]}\.{path[-1]}: ") as err:
            C.from_dict(C.TrainConfig, data)
        assert repr(node[path[-1]]) in str(err.value)
    # a float field takes an integer, as JSON writes whole numbers
    assert C.from_dict(C.TrainConfig, {"env": {"control": {"kp": 150}}}).env.control.kp == 150
    listed = tmp_path / "list.json"
    listed.write_text("[1, 2]")
    with pytest.raises(ValueError, match=r"list\.json: must be a JSON object of TrainConfig fields"):
        C.load(C.TrainConfig, listed)
    typed = tmp_path / "typed.json"
    typed.write_text(json.dumps({"env": {"num_envs": "many"}}))
    with pytest.raises(ValueError, match=r"typed\.json: EnvConfig\.num_envs: must be an integer, got 'many'"):
        C.load(C.TrainConfig, typed)


def _owned_leaves(cls, prefix: tuple[str, ...] = ()):
    """(path, field, name of the dataclass that owns the leaf) for every leaf of ``cls``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from _owned_leaves(hints[f.name], (*prefix, f.name))
        else:
            yield (*prefix, f.name), f, cls.__name__


def test_retired_fields_of_older_configs_are_read_and_dropped(tmp_path):
    """config.json files and checkpoints of an earlier csd carry ppo.cuda_graphs and ppo.overlap_updates,
    folded into fast_update since; anywhere else, or as a flag, they are unknown."""
    cfg = C.TrainConfig(iterations=5)
    data = C.to_dict(cfg)
    data["ppo"] |= {"cuda_graphs": False, "overlap_updates": True}
    old = tmp_path / "config.json"
    old.write_text(json.dumps(data))
    assert C.load(C.TrainConfig, old) == cfg
    with pytest.raises(ValueError, match=r"TrainConfig\.env: unknown key\(s\) \['cuda_graphs'\]"):
        C.from_dict(C.TrainConfig, {"env": {"cuda_graphs": True}})
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--no-cuda-graphs"])
