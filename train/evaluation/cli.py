"""The ``csd eval`` command tree (:func:`add_parser`, which ``train.cli`` calls) and its commands."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from csd import metrics
from csd.checks import existing_file, writable_folder
from csd.config import report_cpu_defaults, resolve_device
from csd.env.registry import policy_dt
from csd.policies import SHIPPED, SHIPPED_EVAL, checkpoint_file
from train.checkpoint import env_of, read_checkpoint, require_robot, run_config
from train.evaluation import axes as ax
from train.evaluation import coverage as cov
from train.evaluation import goal as gl
from train.evaluation import speed as sp
from train.evaluation.compare import Comparison, compare, summary_table, training_curves
from train.evaluation.export import export_run
from train.evaluation.loading import CPU_MAX_WORLDS, load_run, open_run, require_latent_space
from train.evaluation.rollouts import recording
from train.run_dir import CURVE_TAGS

RECORD_SUFFIXES = (".usd", ".usda", ".usdc")
COMPARE_OUT = "eval-compare"
"""``csd eval compare``'s output folder unless ``--out`` names one."""


def _options(cls: type, args: argparse.Namespace, **given):
    """The options dataclass ``cls`` of a command: each field from the flag of its name, unless ``given``."""
    return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls) if hasattr(args, f.name)} | given)


def _out(args: argparse.Namespace, default: Path | None = None, loaded: dict | None = None) -> Path:
    """The command's output folder (``--out``, else ``default``, else ``<run>/eval``), made and checked
    before the command's rollouts, so none is lost to a folder that cannot be written; the device and
    the checkpoint are checked first, so a wrong one leaves no folder behind, and the folders it makes
    are noted in ``args.made_folders`` for :func:`_command` to remove again after an error. ``loaded``: the
    command's one ``--checkpoint`` as already read, so that ``--robot`` does not read it again."""
    if getattr(args, "device", None):
        resolve_device(args.device, name="--device")
    for checkpoint in [args.checkpoint] if getattr(args, "checkpoint", None) else getattr(args, "checkpoints", []):
        existing_file(checkpoint, "checkpoint")
        if getattr(args, "robot", None):
            require_robot(args.robot, read_checkpoint(checkpoint) if loaded is None else loaded, checkpoint)
    folder = Path(args.out) if args.out else default or Path(args.checkpoint).resolve().parent / "eval"
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    folder = writable_folder(folder, "--out" if args.out else "the output folder (--out)")
    args.made_folders = made
    return folder


def _command(func: Callable[[argparse.Namespace], None]) -> Callable[[argparse.Namespace], None]:
    """An eval command with the checks and defaults every command shares: ``--record`` checked before any
    work, CPU-sized defaults for the flags not given, and no empty output folder left behind by an error."""

    @functools.wraps(func)
    def run(args: argparse.Namespace) -> None:
        if getattr(args, "checkpoint", None) == SHIPPED:
            args.checkpoint = str(checkpoint_file(SHIPPED))
            args.out = args.out or str(SHIPPED_EVAL)
        if getattr(args, "checkpoints", None):
            args.checkpoints = [str(checkpoint_file(c)) for c in args.checkpoints]
        record, video = getattr(args, "record", None), getattr(args, "video", None)
        if record and video:
            raise ValueError(f"--record {record} and --video {video}: a rollout records into one file; pass one")
        if video:
            from train.play.video import check_video

            check_video(video, "--video")
        if record:
            if Path(record).suffix not in RECORD_SUFFIXES:
                raise ValueError(f"--record {record}: a USD file name ends in {', '.join(RECORD_SUFFIXES)}")
            writable_folder(Path(record).resolve().parent, "--record", create=False)
        if getattr(args, "trajectories", 0) is None:
            kind = torch.device(resolve_device(args.device, name="--device")).type
            args.trajectories = sp.TRAJECTORIES[kind]
            if kind == "cpu":
                report_cpu_defaults(f"csd eval {args.eval_command} on the CPU", {"--trajectories": args.trajectories})
        try:
            func(args)
        except BaseException:
            for folder in getattr(args, "made_folders", []):  # innermost first; a folder with results stays
                if any(folder.iterdir()):
                    break
                folder.rmdir()
            raise

    return run


def _speed(args: argparse.Namespace) -> None:
    loaded = read_checkpoint(args.checkpoint)
    out = _out(args, loaded=loaded)
    run = open_run(args.checkpoint, args.device, args.num_envs, args.trajectories, args.steps, loaded)
    with recording(args.record, run) as rec:
        r = sp.evaluate_speed(run, out, args.trajectories, args.steps, args.bins, seed=args.seed, recorder=rec)
    what = run.config.env.scene.robot if getattr(run.env, "scene", None) is not None else run.env.kind
    print(f"speed of the {what}: mean {r['mean']:.3f} m/s, std {r['std']:.3f}, below {r['slow_threshold']} m/s: "
          f"{r['fraction_below']:.1%} ({r['trajectories']} trajectories) → {out}")


def _coverage(args: argparse.Namespace) -> None:
    loaded = read_checkpoint(args.checkpoint)
    out = _out(args, loaded=loaded)
    run = open_run(args.checkpoint, args.device, args.num_envs, args.directions * args.magnitudes, args.steps,
                   loaded)
    with recording(args.record, run) as rec:
        r = cov.evaluate_coverage(run, out, args.directions, args.magnitudes, args.steps, args.cell, rec)
    print(f"coverage: {r['occupied_cells']} cells, distance mean {r['distance_mean']:.2f} m, "
          f"max {r['distance_max']:.2f} m → {out}")
    if r["latent_displacement"] is not None and not np.any(r["latent_displacement"]):
        _constant_phi(args.checkpoint, "no skill moved φ")


def _goal(args: argparse.Namespace) -> None:
    if args.steps is not None and args.goal_time is not None:
        raise ValueError("--steps and --goal-time both set how long each goal is tracked (--steps: all the goals of "
                         "a world together); give one")
    loaded = read_checkpoint(args.checkpoint)
    cfg = run_config(loaded, args.checkpoint)
    require_latent_space(cfg, args.checkpoint)

    def goals(has_heading: bool) -> np.ndarray:
        return gl.goal_sets(cfg.skill.skill_dim, has_heading, args.checkpoint, _options(gl.GoalSets, args))

    # The world and goal counts size the env, before it tells whether its state has a heading.
    worlds, per_world, _ = goals(True).shape
    steps_per_goal = gl.goal_steps(cfg.env.episode_length, args.open_loop, args.goal_time,
                                   policy_dt(cfg, *env_of(loaded)))
    if args.steps:
        steps_per_goal = max(1, args.steps // per_world)
    out = _out(args, loaded=loaded)
    spawn = None if args.spawn_yaw_range is None else {"spawn_yaw_range": args.spawn_yaw_range}
    run = open_run(args.checkpoint, args.device, args.num_envs, worlds, steps_per_goal * per_world, loaded, spawn)
    if spawn and run.quat_columns is None:
        raise ValueError(f"--spawn-yaw-range: {args.checkpoint}'s env has no base heading to turn")
    caption = None
    if args.video:
        from train.play.session import describe_policy

        caption = [describe_policy(run), f"goal tracking: each world walks to its goal, {per_world} in turn"
                   if per_world > 1 else "goal tracking: each world walks to its goal"]
    with recording(args.record or args.video, run, caption) as rec:
        tracking = _options(gl.GoalTracking, args, goal_time=steps_per_goal * run.dt)
        r = gl.evaluate_goal(run, out, goals(run.env.base_heading is not None), tracking, rec)
    s = r["summary"]
    err = "-" if s["final_error_mean"] is None else f"{s['final_error_mean']:.3f} m"
    print(f"goal: success {s['success_rate']:.1%}, final error {err}, overshoots {s['overshoots_mean']:.2f}, "
          f"falls {s['fall_fraction']:.1%} → {out}")
    if "by_turn" in s:
        print("goal: by the shorter turn from the start to the goal's yaw: " + "; ".join(
            f"{label} {t['goals']} goals, success {'-' if t['success_rate'] is None else format(t['success_rate'], '.1%')}"
            for label, t in (("through ±π", s["by_turn"]["through_pi"]), ("not", s["by_turn"]["not_through_pi"]))))
    if r["constant_latent"]:
        _constant_phi(args.checkpoint, "z = φ(g) − φ(s) was 0 at every step, so the policy was given no goal")


def _axes(args: argparse.Namespace) -> None:
    loaded = read_checkpoint(args.checkpoint)
    cfg = run_config(loaded, args.checkpoint)
    require_latent_space(cfg, args.checkpoint)
    if args.skills <= 0:
        raise ValueError(f"--skills must be > 0, got {args.skills}")
    out = _out(args, loaded=loaded)
    run = open_run(args.checkpoint, args.device, args.num_envs, max(args.skills, 2 * cfg.skill.skill_dim),
                   args.steps, loaded)
    print(ax.markdown(ax.evaluate_axes(run, out, args.skills, args.steps, args.seed)), end="")
    print(f"→ {out}")


def _constant_phi(checkpoint: str, what: str) -> None:
    print(f"warning: φ of {checkpoint} is constant on these rollouts: {what} (its training's "
          "Skill/encoder_live_units says when φ died)", file=sys.stderr)


def _compare(args: argparse.Namespace) -> None:
    out = _out(args, Path(COMPARE_OUT))
    compare(args.checkpoints, args.labels, out, _options(Comparison, args))


def _curves(args: argparse.Namespace) -> None:
    out = _out(args, Path("eval-curves"))
    curves = training_curves(args.runs, args.labels, out, args.last)
    for label, c in curves.items():
        mean, top = (v[np.isfinite(v)][-1] for v in (c[CURVE_TAGS[0]], c[CURVE_TAGS[1]]))
        print(f"{label}: {len(c['env_steps'])} iterations ({c['no_episode_end']} with no finished episode), "
              f"{c['env_steps'][-1]:.3g} env steps, last distance mean {mean:.2f} m, max {top:.2f} m")
        r = c["run"]
        revisions = ", ".join(g["revision"][:7] + (" (dirty)" if g["dirty"] else "") for g in r["revisions"])
        timing = "" if r["training_minutes"] is None else \
            f" in {r['training_minutes']:.1f} min of training, {r['env_steps_per_s']:,.0f} env-steps/s"
        print(f"{label}: {r['command']} at {revisions}: {r['iterations']} iterations{timing}")
        t = c["time_to_skills"]
        if t is not None:
            print(f"{label}: {t['fraction']:.0%} of the final distance mean ({t['final']:.2f} m) at iteration "
                  f"{t['iteration']}, {t['env_steps']:.3g} env steps, {t['wall_s'] / 60:.1f} min of training")
    print(f"the last {args.last} iterations:")
    print(summary_table(curves), end="")
    print(f"→ {out}")


def _export(args: argparse.Namespace) -> None:
    missing = [name for name in ("onnx", "onnxruntime") if importlib.util.find_spec(name) is None]
    if missing:
        raise ValueError(f"csd eval export needs the package{'s' if len(missing) > 1 else ''} {' and '.join(missing)}: "
                         f"pip install {' '.join(missing)}")
    loaded = read_checkpoint(args.checkpoint)
    require_latent_space(run_config(loaded, args.checkpoint), args.checkpoint)
    out = _out(args, Path(args.checkpoint).resolve().parent / "export", loaded)
    run = load_run(args.checkpoint, args.device, 1, loaded=loaded)
    info = export_run(run, out)
    worst = max(info["onnx_max_abs_error"].values())
    print(f"exported policy, encoder and goal policy to {out} (ONNX vs torch max |Δ| {worst:.2e})")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``csd eval`` command tree."""
    ev = sub.add_parser("eval", help="evaluate a checkpoint: speed, coverage, goal tracking, latent axes, comparison, export")
    ev_sub = ev.add_subparsers(dest="eval_command", required=True)
    trajectories = f"(default: {sp.TRAJECTORIES['cuda']}; {sp.TRAJECTORIES['cpu']} on the CPU)"

    def checkpoint_flag(p: argparse.ArgumentParser) -> None:
        p.add_argument("--checkpoint", default=SHIPPED,
                       help=f"checkpoint file (model_<k>.pt of a run, or an exported inference.pt); {SHIPPED}: the "
                            f"policy csd ships, its results in {SHIPPED_EVAL}/ unless --out (default: {SHIPPED})")

    def common(p: argparse.ArgumentParser, checkpoint: bool = True, out: str = "<run>/eval") -> None:
        if checkpoint:
            checkpoint_flag(p)
        p.add_argument("--device", default="auto", help="cuda:N, cpu, or auto (default: auto)")
        robot(p)
        p.add_argument("--out", default=None, help=f"output folder (default: {out})")
        p.add_argument("--num-envs", type=int, default=None,
                       help=f"parallel worlds (default: one per rollout, up to the run's num_envs; {CPU_MAX_WORLDS} on CPU)")
        p.add_argument("--steps", type=int, default=None, help="policy steps per rollout (default: the run's episode)")

    def robot(p: argparse.ArgumentParser) -> None:
        p.add_argument("--robot", default="", help="the robot the checkpoints must have trained, one of robots/; a "
                                                   "policy runs on its own robot (default: the checkpoint's)")

    def record(p: argparse.ArgumentParser) -> None:
        p.add_argument("--record", default=None, metavar="FILE.usd",
                       help="write the (first batch of the) rollout as time-sampled USD (ANYmal env only)")

    p = ev_sub.add_parser("speed", help="histogram of the episode-mean base speed under uniform skills (Fig. 2)")
    common(p)
    record(p)
    p.add_argument("--trajectories", type=int, default=None, help=f"episodes {trajectories}")
    p.add_argument("--bins", type=int, default=sp.BINS,
                   help=f"equal bins over 0–{sp.MAX_SPEED:g} m/s, more of the same width up to the fastest speed "
                        f"(default: {sp.BINS})")
    p.add_argument("--seed", type=int, default=0, help="seed of the skill draws (default: 0)")
    p.set_defaults(func=_speed)

    p = ev_sub.add_parser("coverage", help="skills on a circle with varying magnitude: paths, cells, distances")
    common(p)
    record(p)
    p.add_argument("--directions", type=int, default=cov.DIRECTIONS, help=f"skill directions (default: {cov.DIRECTIONS})")
    p.add_argument("--magnitudes", type=int, default=cov.MAGNITUDES,
                   help=f"magnitudes from R/M to R (default: {cov.MAGNITUDES})")
    p.add_argument("--cell", type=float, default=cov.CELL, help=f"coverage cell size [m] (default: {cov.CELL:g})")
    p.set_defaults(func=_coverage)

    p = ev_sub.add_parser("goal", help="zero-shot goal tracking with z_des = φ(s_des) − φ(s_t)")
    common(p)
    record(p)
    p.add_argument("--video", default=None, metavar="FILE.mp4",
                   help="render the first batch of worlds headless into FILE.mp4 or FILE.gif, as csd play --video "
                        "does, each world's goal drawn")
    p.add_argument("--goals", default=None, help="CSV file with header x,y or x,y,yaw (default: a ring of goals)")
    p.add_argument("--sequence", action="store_true", help="the file's goals are one sequence for one world")
    p.add_argument("--random-goals", type=int, default=0, help="this many worlds with random goals instead")
    p.add_argument("--sequence-length", type=int, default=1, help="successive random goals per world (default: 1)")
    p.add_argument("--ring", type=int, default=gl.RING, help=f"goals on the default ring (default: {gl.RING})")
    p.add_argument("--goal-distance", type=float, default=gl.RING_DISTANCE,
                   help=f"ring radius [m] (default: {gl.RING_DISTANCE:g})")
    p.add_argument("--goal-extent", type=float, default=gl.GOAL_EXTENT,
                   help=f"random goals within this distance of the spawn (and beyond {gl.GOAL_MIN_DISTANCE} m) [m] "
                        f"(default: {gl.GOAL_EXTENT:g})")
    p.add_argument("--goal-time", type=float, default=None,
                   help=f"seconds per goal (default: {gl.CLOSED_LOOP_EPISODES} training episodes, one with "
                        "--open-loop; --steps instead: the steps of all a world's goals)")
    p.add_argument("--switch", choices=("time", "reach"), default="time",
                   help="next goal after --goal-time, or as soon as the current one is reached (default: time)")
    p.add_argument("--open-loop", action="store_true", help="keep z_des from the step a goal becomes active")
    p.add_argument("--reach-radius", type=float, default=metrics.REACH_RADIUS,
                   help=f"reach tolerance [m] (default: {metrics.REACH_RADIUS})")
    p.add_argument("--heading-tolerance", type=float, default=metrics.HEADING_TOLERANCE,
                   help=f"heading tolerance [rad] (default: {metrics.HEADING_TOLERANCE})")
    p.add_argument("--seed", type=int, default=0, help="seed of random goals (default: 0)")
    p.add_argument("--spawn-yaw-range", type=float, default=None,
                   help="the robots spawn facing a yaw uniform in ± this [rad] (default: the run's; 0: every robot "
                        "starts facing +x, as the paper's heading figure starts them)")
    p.set_defaults(func=_goal)

    p = ev_sub.add_parser("axes", help="how far moving and turning the base move φ, and what a skill along each "
                                       "latent axis does")
    common(p)
    p.add_argument("--skills", type=int, default=ax.SKILLS,
                   help=f"random skills of length {ax.SKILL_FRACTION:g} R whose states are probed, and as many from "
                        f"the prior whose steps' skill error is split (default: {ax.SKILLS})")
    p.add_argument("--seed", type=int, default=0, help="seed of the random skills (default: 0)")
    p.set_defaults(func=_axes)

    p = ev_sub.add_parser("compare", help="speed, coverage and goal metrics of several checkpoints side by side")
    p.add_argument("--checkpoints", nargs="+", required=True,
                   help=f"checkpoint files ({SHIPPED}: the policy csd ships)")
    p.add_argument("--labels", nargs="+", default=None, help="one label per checkpoint (default: run folder names)")
    p.add_argument("--trajectories", type=int, default=None, help=f"speed episodes per run {trajectories}")
    p.add_argument("--xy", action="store_true",
                   help="also compare_xy.png: every run's coverage XY paths on one fixed, shared axis scale")
    p.add_argument("--xy-extent", type=float, default=None,
                   help="± axis limit of compare_xy.png [m] (default: the farthest any run got from the origin, rounded up)")
    common(p, checkpoint=False, out=COMPARE_OUT)
    p.set_defaults(func=_compare)

    p = ev_sub.add_parser("curves", help="mean and max travelled distance over training, from the runs' logs")
    p.add_argument("--runs", nargs="+", required=True, help="run directories (with config.json and TensorBoard logs)")
    p.add_argument("--labels", nargs="+", default=None, help="one label per run (default: folder names)")
    p.add_argument("--last", type=int, default=10, help="curves.md averages each run's last this many iterations")
    p.add_argument("--out", default=None, help="output folder (default: eval-curves)")
    p.set_defaults(func=_curves)

    p = ev_sub.add_parser("export", help="policy, encoder and goal controller to ONNX and TorchScript")
    checkpoint_flag(p)
    p.add_argument("--device", default="cpu", help="device to load on (exports are CPU; default: cpu)")
    robot(p)
    p.add_argument("--out", default=None, help="output folder (default: <run>/export)")
    p.set_defaults(func=_export)

    for command in ev_sub.choices.values():
        command.set_defaults(func=_command(command.get_default("func")))
