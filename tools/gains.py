"""The PD gains compared by what they do to the robot: the stance they hold, the joint speeds the first
policy's random actions reach, and the reward balance those actions meet.

    python -m tools.gains --robot anymal_c --kp 150 40 --kd 5 --actuator dc --num-envs 16

For each gain pair, two rollouts of ``--steps`` policy steps from the reset pose: zero actions (the
nominal stance; the base height and knee sag are read over the last third), and actions drawn from
N(0, 1) every step (a fresh policy's, whose std starts at 1), terminations and resets as in training.
Prints one Markdown table.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Sequence
from typing import get_args, get_type_hints

import numpy as np
import torch
import warp as wp

from csd.config import ControlConfig, EnvConfig, SceneConfig, TrainConfig, with_robot_defaults
from csd.env.anymal import AnymalEnv
from kernels.layout import FOOT_GROUP0, FOOT_GROUPS
from kernels.rewards import TERMS


def _knee_columns(env: AnymalEnv) -> tuple[np.ndarray, np.ndarray]:
    """(columns of the knees, each leg's last joint, in ``joint_q``, their nominal angles [rad])."""
    robot = env.scene.robot
    knees = [robot.joint_order.index(leg.joints[-1]) for leg in robot.legs]
    return env.scene.joint_q_index.numpy()[knees], np.asarray(robot.nominal_q)[knees]


def measure(cfg: EnvConfig, steps: int, device: str, seed: int = 0) -> dict[str, float]:
    """Stance and random-action statistics of one env config (see the module's docstring)."""
    env = AnymalEnv(cfg, skill_dim=2, device=device, seed=seed)
    joint_q, joint_qd = wp.to_torch(env.d.joint_q), wp.to_torch(env.d.joint_qd)
    qd_cols = torch.as_tensor(env.scene.joint_qd_index.numpy(), device=device, dtype=torch.long)
    knee_cols, knee_nom = _knee_columns(env)
    zeros = torch.zeros(env.num_envs, env.num_actions, device=device)
    heights, sags = [], []
    for k in range(steps):
        env.step(zeros)
        if k >= steps - steps // 3:
            heights.append(joint_q[:, 2].mean().item())
            sags.append(np.abs(joint_q[:, knee_cols].cpu().numpy() - knee_nom).mean())
    env.scene.update_contacts()
    force = wp.to_torch(env.scene.contact_force)
    out = {"base height [m]": float(np.mean(heights)), "knee sag [rad]": float(np.mean(sags)),
           "feet down": float((force[:, list(FOOT_GROUPS)] > cfg.contact_threshold).sum(1).float().mean()),
           "other bodies down": float((force[:, :FOOT_GROUP0] > cfg.contact_threshold).sum(1).float().mean())}

    env.reset()
    gen = torch.Generator(device=device).manual_seed(seed)
    speeds, terms, falls = [], torch.zeros(len(TERMS), device=device), 0.0
    for _ in range(steps):
        _, _, done, extras = env.step(torch.randn(env.num_envs, env.num_actions, generator=gen, device=device))
        speeds.append(joint_qd[:, qd_cols].abs().flatten().cpu())
        terms += wp.to_torch(env.d.terms).mean(0)
        falls += (done - extras["time_outs"]).sum().item()
    speed = torch.cat(speeds).numpy()
    limit = env.m.joint_vel_limit
    per_step = (terms / steps).cpu().numpy()
    out |= {
        "|q̇| p50 [rad/s]": float(np.percentile(speed, 50)),
        "|q̇| p99 [rad/s]": float(np.percentile(speed, 99)),
        f"share > {limit:g} rad/s": float((speed > limit).mean()),
        "falls per world-second": falls / (env.num_envs * steps * env.dt),
        "r_ext per step": float(per_step.sum()),
    }
    out |= {f"{name} per step": float(v) for name, v in zip(TERMS, per_step, strict=True)}
    return out


def table(rows: dict[str, dict[str, float]]) -> str:
    """A Markdown table: one column per measured config, one row per quantity."""
    names = list(rows)
    keys = list(next(iter(rows.values())))
    lines = ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines += [f"| {k} | " + " | ".join(f"{rows[n][k]:.4g}" for n in names) + " |" for k in keys]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.gains", description=__doc__.split("\n\n")[0])
    p.add_argument("--robot", default=SceneConfig.robot, help="the robot, one of robots/ (default: %(default)s)")
    p.add_argument("--kp", type=float, nargs="+", default=None, help="PD stiffnesses [N·m/rad] to compare "
                   "(default: the robot's)")
    p.add_argument("--kd", type=float, default=None, help="PD damping [N·m·s/rad] (default: the robot's)")
    p.add_argument("--actuator", choices=get_args(get_type_hints(ControlConfig)["actuator"]), nargs="+", default=["dc"], help="drive models to compare")
    p.add_argument("--num-envs", type=int, default=16, help="worlds")
    p.add_argument("--steps", type=int, default=150, help="policy steps of each rollout")
    p.add_argument("--device", default="cpu", help="cpu or cuda:N")
    args = p.parse_args(argv)
    base = with_robot_defaults(TrainConfig(env=EnvConfig(num_envs=args.num_envs, scene=SceneConfig(robot=args.robot))),
                               given=()).env
    kd = base.control.kd if args.kd is None else args.kd
    rows = {}
    for actuator in args.actuator:
        for kp in args.kp or [base.control.kp]:
            control = dataclasses.replace(base.control, kp=kp, kd=kd, actuator=actuator)
            rows[f"{args.robot}: kp {kp:g}, kd {kd:g}, {actuator}"] = measure(
                dataclasses.replace(base, control=control), args.steps, args.device)
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
