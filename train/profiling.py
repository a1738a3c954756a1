"""``csd profile``: :mod:`tools.profile` on the runners a training run builds."""

from __future__ import annotations

import argparse
import dataclasses

import torch

from csd.checks import check_device
from csd.config import TrainConfig, differences, load, report_cpu_defaults, with_robot_defaults
from tools import profile
from train.runner import apply_variant
from train.skill_runner import SkillRunner, build_run


def build_runner(cfg: TrainConfig, device: str) -> SkillRunner:
    """The run of ``cfg`` (its variant and its robot's defaults applied) on ``device`` as :func:`train.runner.train` builds it
    (:func:`train.skill_runner.build_run`), with no run directory."""
    given = {path for path, _, _ in differences(TrainConfig(), cfg)}
    cfg = dataclasses.replace(with_robot_defaults(apply_variant(cfg, given), given), device=device)
    return build_run(cfg, device)


def run_from_args(a: argparse.Namespace) -> list[profile.Profile]:
    """``csd profile`` with the flags of :func:`tools.profile.add_arguments`."""
    num_envs = a.num_envs
    if num_envs is None:
        kind = torch.device(check_device(a.device, "--device")).type
        num_envs = profile.NUM_ENVS[kind]
        if kind == "cpu":
            report_cpu_defaults("csd profile on the CPU", {"--num-envs": num_envs})
    cfg = load(TrainConfig, a.config) if a.config else None
    if a.robot is not None:
        base = cfg or TrainConfig()
        base = dataclasses.replace(base, env=dataclasses.replace(
            base.env, scene=dataclasses.replace(base.env.scene, robot=a.robot)))
        cfg = with_robot_defaults(base, given=() if a.config is None else
                                  {path for path, _, _ in differences(TrainConfig(), base)} - {"env.scene.robot"})
    if cfg is not None and a.method is None:
        cfg = cfg.env
    options = profile.ProfileOptions(num_envs, a.device, a.steps, a.format, a.out, a.method, a.iterations)
    return profile.run(options, build_runner, cfg)
