"""The PD gains compared by what they do to the robot: the stance they hold, the joint speeds the first
policy's random actions reach, and the reward balance those actions meet.

    python -m tools.gains --kp 150 40 --kd 5 --actuator dc --num-envs 16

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

from csd.config import ControlConfig, EnvConfig
from csd.env.anymal import AnymalEnv
from kernels.rewards import TERMS


def _knee_columns(env: AnymalEnv) -> tuple[np.ndarray, np.ndarray]:
    """(columns of the knees in ``joint_q``, their nominal angles [rad])."""
    order = env.scene.robot.joint_order
    knees = [i for i, name in enumerate(order) if name.endswith("_KFE")]
    return env.scene.joint_q_index.numpy()[knees], np.asarray(env.scene.robot.nominal_q)[knees]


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
    out = {"base height [m]": float(np.mean(heights)), "knee sag [rad]": float(np.mean(sags))}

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
    p.add_argument("--kp", type=float, nargs="+", default=[150.0, 40.0], help="PD stiffnesses [N·m/rad] to compare")
    p.add_argument("--kd", type=float, default=ControlConfig.kd, help="PD damping [N·m·s/rad]")
    p.add_argument("--actuator", choices=get_args(get_type_hints(ControlConfig)["actuator"]), nargs="+", default=["dc"], help="drive models to compare")
    p.add_argument("--num-envs", type=int, default=16, help="worlds")
    p.add_argument("--steps", type=int, default=150, help="policy steps of each rollout")
    p.add_argument("--device", default="cpu", help="cpu or cuda:N")
    args = p.parse_args(argv)
    base = EnvConfig(num_envs=args.num_envs)
    rows = {}
    for actuator in args.actuator:
        for kp in args.kp:
            control = dataclasses.replace(base.control, kp=kp, kd=args.kd, actuator=actuator)
            rows[f"kp {kp:g}, kd {args.kd:g}, {actuator}"] = measure(
                dataclasses.replace(base, control=control), args.steps, args.device)
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
