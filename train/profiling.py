"""``csd profile``: :mod:`tools.profile` on the runners a training run builds."""

from __future__ import annotations

import argparse
import dataclasses

import torch

from csd.config import (COMMAND_LINE, TrainConfig, differences, load, overrides_of, report_cpu_defaults, resolve,
                        resolve_device, with_robot_defaults)
from tools import profile
from train.skill_runner import SkillRunner, build_run


def build_runner(cfg: TrainConfig, device: str) -> SkillRunner:
    """The run of ``cfg`` on ``device`` as :func:`train.runner.train` builds it (:func:`csd.config.resolve`, the
    fields ``cfg`` sets against its variant kept; :func:`train.skill_runner.build_run`), with no run directory."""
    given = dict.fromkeys(overrides_of(cfg), COMMAND_LINE) | {"device": COMMAND_LINE}
    return build_run(resolve(dataclasses.replace(cfg, device=device), given).config)


def run_from_args(a: argparse.Namespace) -> list[profile.Profile]:
    """``csd profile`` with the flags of :func:`tools.profile.add_arguments`."""
    device = resolve_device(a.device, name="--device")
    num_envs = a.num_envs
    if num_envs is None:
        kind = torch.device(device).type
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
    options = profile.ProfileOptions(num_envs, device, a.steps, a.format, a.out, a.method, a.iterations)
    return profile.run(options, build_runner, cfg)
