"""``csd eval axes``: what a trained φ's latent axes encode, where the base is and which way it faces.

Three measurements, written to ``axes.json`` and printed as Markdown:

- **Sensitivity.** At the spawn states of an episode under random skills of length 0.8 R, and at the last
  states of the worlds that did not fall, the latent step φ(s') − φ(s) of the same state with the base moved
  1 m along world x, 1 m along world y, or turned 0.5 rad about world z
  (:meth:`csd.goal.GoalController.desired_state`, as goal tracking builds s_goal). Each state gives a d × 3
  matrix: its columns' norms and singular values, averaged over the states, and for d = 3 the share of the
  turn's step outside the plane of the two moves' (1: the turn has a latent direction of its own, a heading
  axis; 0: turning reads as moving). And the latent step of a small turn through yaw ±π against the same turn
  through 0, the quaternion on the env's cover: with ``EnvConfig.unique_quat`` the state jumps by 2 there, and
  a φ that tears there sends a goal across ±π the long way round.
- **Where the skill error sits.** Of an episode's transitions under skills from the run's prior, as training
  draws them, three subsets and their share of the skill error e and of the constraint c summed (the two terms
  of φ's loss): the steps whose base turns through yaw ±π, the steps after the base has turned a full
  revolution from its spawn (φ is a function of the orientation, so a skill that keeps spinning must tear
  somewhere on every turn), and the 1 % of steps with the largest e. Where φ tears, a few steps carry most of e.
- **Axis skills.** One episode per skill ±0.8 R along each latent axis: the yaw it turns [rad] and the base's
  displacement [m].
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from csd.goal import GoalController, replace_yaw, yaw_of_quat
from train.evaluation.loading import LoadedRun
from train.evaluation.rollouts import Rollout, base_xy, base_yaw, latents, rollout_skills, write_json

PROBES = (("x", 1.0), ("y", 1.0), ("yaw", 0.5))
"""The probe moves: name and size ([m] along world x or y, [rad] about world z)."""
WRAP_TURN = 0.02
"""[rad] the turn through yaw ±π (and through 0) whose latent step says whether φ tears at ±π."""
SKILL_FRACTION = 0.8
"""Skills of this fraction of the radius R (inside the prior's support, away from its rim)."""
SKILLS = 64
"""Random skills (worlds) of the sensitivity rollout, and skills from the prior of the error subsets', by default."""


def sensitivity(encoder: Callable[[torch.Tensor], torch.Tensor], states: torch.Tensor,
                position_columns: tuple[int, int], quat_columns: tuple[int, int], unique_quat: bool = False) -> dict:
    """The latent step of each probe move at raw states (B, S) (see the module's docstring; ``unique_quat``: the
    states' quaternions are kept to w ≥ 0, the env's ``unique_quat``).

    Returns ``column_norm`` {probe: mean ‖Δφ‖}, ``singular_values`` (min(d, 3),) averaged over the states,
    for d = 3 ``turn_outside_moves``: the mean share of the turn's ‖Δφ‖ normal to the moves' plane (else None),
    and ``wrap_turn`` {"through_pi", "through_zero"}: the mean ‖Δφ‖ of a :data:`WRAP_TURN` turn through each.
    """
    gc = GoalController(encoder, position_columns, quat_columns, radius=1.0, unique_quat=unique_quat)
    p0, (q0, q1) = position_columns[0], quat_columns
    here = torch.cat((states[:, p0:p0 + 2], yaw_of_quat(states[:, q0:q1])[:, None]), dim=1)
    with torch.no_grad():
        phi = encoder(states)
        moves = []
        for k, (_, size) in enumerate(PROBES):
            goal = here.clone()
            goal[:, k] += size
            moves.append(encoder(gc.desired_state(states, goal)) - phi)
        wrap = {}
        for name, centre in (("through_pi", torch.pi), ("through_zero", 0.0)):
            yaw = torch.full((len(states),), centre - WRAP_TURN / 2, dtype=states.dtype, device=states.device)
            before = torch.cat((states[:, :q0], replace_yaw(states[:, q0:q1], yaw, unique_quat), states[:, q1:]), 1)
            turned = gc.desired_state(before, torch.cat((here[:, :2], yaw[:, None] + WRAP_TURN), dim=1))
            wrap[name] = float(torch.linalg.vector_norm(encoder(turned) - encoder(before), dim=1).mean())
    J = torch.stack(moves, dim=2).double()  # (B, d, probes)
    outside = None
    if J.shape[1] == 3:
        normal = torch.nn.functional.normalize(torch.linalg.cross(J[:, :, 0], J[:, :, 1], dim=1), dim=1)
        turn = J[:, :, 2]
        outside = float(((normal * turn).sum(1).abs() / torch.linalg.vector_norm(turn, dim=1).clamp_min(1e-12)).mean())
    return {
        "column_norm": {name: float(n) for (name, _), n in zip(PROBES, torch.linalg.vector_norm(J, dim=1).mean(0))},
        "singular_values": torch.linalg.svdvals(J).mean(0).tolist(),
        "turn_outside_moves": outside,
        "wrap_turn": wrap,
    }


LARGEST = 0.01
"""The share of the valid transitions, those with the largest skill error, that :func:`evaluate_axes` reports."""


def subset_shares(skill_error: np.ndarray, constraint: np.ndarray | None, chosen: np.ndarray,
                  valid: np.ndarray) -> dict:
    """The ``chosen`` transitions among the ``valid`` ones (all (B, T)) and what they carry: the mean skill error e
    of all, of them and of the others (``None`` for an empty set), their share of its sum, and the sum of the
    constraint c (``None``: unconstrained) over them and over the others."""
    mine, others = chosen & valid, ~chosen & valid

    def mean(m: np.ndarray) -> float | None:
        return float(skill_error[m].mean()) if m.any() else None

    out = {"transitions": int(valid.sum()), "chosen": int(mine.sum()), "skill_error_mean": mean(valid),
           "skill_error_mean_chosen": mean(mine), "skill_error_mean_others": mean(others),
           "skill_error_share": float(skill_error[mine].sum() / max(skill_error[valid].sum(), 1e-12)),
           "constraint_sum_chosen": None, "constraint_sum_others": None}
    if constraint is not None:
        out |= {"constraint_sum_chosen": float(constraint[mine].sum()),
                "constraint_sum_others": float(constraint[others].sum())}
    return out


def error_subsets(skill_error: np.ndarray, constraint: np.ndarray | None, yaw: np.ndarray, valid: np.ndarray) -> dict:
    """:func:`subset_shares` of the transitions (B, T) through yaw ±π, past a full turn from the spawn, and with the
    :data:`LARGEST` share of the largest e, from the base yaw (B, T + 1) [rad] of the states."""
    turned = np.abs(np.unwrap(yaw, axis=1) - yaw[:, :1])[:, 1:]
    cut = np.quantile(skill_error[valid], 1.0 - LARGEST)
    return {name: subset_shares(skill_error, constraint, chosen, valid)
            for name, chosen in (("through_pi", np.abs(np.diff(yaw, axis=1)) > np.pi),
                                 ("past_a_full_turn", turned > 2 * np.pi),
                                 ("largest_error", skill_error >= cut))}


def _transition_terms(run: LoadedRun, rollout: Rollout) -> tuple[np.ndarray, np.ndarray | None]:
    """e and (for a constrained method) c of each transition (B, T) of a rollout, under the skills it acted on."""
    states = rollout.states
    phi = torch.from_numpy(latents(run, states)).double()
    y = (phi[:, 1:] - phi[:, :-1]).reshape(-1, phi.shape[-1])
    steps = states.shape[1] - 1
    z = torch.from_numpy(rollout.skills).double().reshape(len(y), -1)
    e = run.objective.skill_error(y, z).reshape(-1, steps).numpy()
    if not run.objective.constrained:
        return e, None
    s = run.encoder.select(torch.from_numpy(states).double().reshape(-1, states.shape[-1]))
    s = s.reshape(states.shape[0], steps + 1, -1)
    c = run.objective.constraint(y, s[:, :-1].reshape(len(y), -1), s[:, 1:].reshape(len(y), -1))
    return e, c.reshape(-1, steps).numpy()


def axis_skills(skill_dim: int, radius: float) -> torch.Tensor:
    """(2d, d): ±``SKILL_FRACTION`` · R along each latent axis, the + skill of an axis first."""
    eye = torch.eye(skill_dim)
    return SKILL_FRACTION * radius * torch.stack([s * e for e in eye for s in (1.0, -1.0)])


def evaluate_axes(run: LoadedRun, out: Path, skills: int = SKILLS, steps: int | None = None, seed: int = 0) -> dict:
    """The measurements (see the module's docstring) of a run whose env has a base heading (the ANYmal's), with
    ``skills`` random skills (and as many from the prior) and episodes of ``steps`` policy steps (default: the
    run's) → ``axes.json``."""
    if run.quat_columns is None:
        raise ValueError(f"{run.path}: its env's state has no base orientation, so φ has no heading to measure")
    steps = steps or int(run.env.max_episode_length)
    g = torch.Generator().manual_seed(seed)
    random = torch.nn.functional.normalize(torch.randn(skills, run.skill_dim, generator=g), dim=1)
    spread = rollout_skills(run, SKILL_FRACTION * run.radius * random, steps, desc="sensitivity")
    standing = torch.from_numpy(spread.valid[:, -1] & ~spread.fell).to(run.device)  # a fallen world ends reset
    states = torch.from_numpy(spread.states).to(run.device)
    end, p0 = states[standing, -1], run.position_columns[0]
    ends = {"spawn": states[:, 0]} | ({"end": end} if len(end) else {})
    walked = torch.linalg.vector_norm(end[:, p0:p0 + 2] - states[standing, 0, p0:p0 + 2], dim=1)
    result = {**run.describe(), "steps": steps, "skills": skills, "seed": seed, "probes": dict(PROBES),
              "end_distance": float(walked.mean()) if len(end) else None,
              "sensitivity": {at: sensitivity(run.encoder, s, run.position_columns, run.quat_columns,
                                              run.env.unique_quat)
                              for at, s in ends.items()}}
    prior = rollout_skills(run, run.prior.sample(skills, g, "cpu"), steps, desc="prior skills")
    result["error_subsets"] = error_subsets(*_transition_terms(run, prior), base_yaw(run, prior.states),
                                            prior.valid[:, 1:] & prior.valid[:, :-1])
    axes = axis_skills(run.skill_dim, run.radius)
    r = rollout_skills(run, axes, steps, desc="axis skills")
    yaw = np.unwrap(base_yaw(run, r.states), axis=1)
    xy = base_xy(run, r.states)
    result["axis_skills"] = [
        {"skill": z.tolist(), "yaw_turned": float(yaw[i, -1] - yaw[i, 0]),
         "displacement": (xy[i, -1] - xy[i, 0]).tolist(), "fell": bool(r.fell[i])}
        for i, z in enumerate(axes)]
    write_json(out / "axes.json", result)
    return result


SUBSETS = (("through_pi", "through yaw ±π"), ("past_a_full_turn", "past a full turn from the spawn"),
           ("largest_error", f"the {LARGEST:.0%} with the largest e"))
"""The subsets of :func:`error_subsets` as the table names them."""


def markdown(result: dict) -> str:
    """The three tables of :func:`evaluate_axes`' result."""
    names = list(result["probes"])
    lines = ["| states | " + " | ".join(f"‖Δφ‖ of {n} {result['probes'][n]:g}" for n in names)
             + f" | singular values | turn outside the moves' plane | ‖Δφ‖ of {WRAP_TURN:g} rad through ±π "
             "| through 0 |",
             "|---|" + "---|" * (len(names) + 4)]
    for at, r in result["sensitivity"].items():
        where = "spawn" if at == "spawn" else f"end ({result['end_distance']:.1f} m out)"
        outside = "" if r["turn_outside_moves"] is None else f"{r['turn_outside_moves']:.2f}"
        lines.append(f"| {where} | " + " | ".join(f"{r['column_norm'][n]:.3g}" for n in names) + " | "
                     + ", ".join(f"{v:.3g}" for v in r["singular_values"]) + f" | {outside} | "
                     + f"{r['wrap_turn']['through_pi']:.3g} | {r['wrap_turn']['through_zero']:.3g} |")
    if "end" not in result["sensitivity"]:
        lines.append("| end | every world fell |" + " |" * (len(names) + 3))
    lines += ["", "| transitions under the prior's skills | of | share of the skill error | mean e of them "
                  "| of the others | c summed over them | over the others |", "|---|---|---|---|---|---|---|"]
    for name, label in SUBSETS:
        t = result["error_subsets"][name]
        cells = [f"{t['chosen']} of {t['transitions']}", f"{t['skill_error_share']:.1%}"] + [
            "" if t[k] is None else f"{t[k]:.4g}" for k in ("skill_error_mean_chosen", "skill_error_mean_others",
                                                            "constraint_sum_chosen", "constraint_sum_others")]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    lines += ["", "| skill | yaw turned [rad] | displacement [m] | fell |", "|---|---|---|---|"]
    for a in result["axis_skills"]:
        lines.append(f"| {', '.join(f'{v + 0.0:g}' for v in a['skill'])} | {a['yaw_turned']:.2f} | "
                     f"{', '.join(f'{v:.2f}' for v in a['displacement'])} | {a['fell']} |")
    return "\n".join(lines) + "\n"
