"""The ``csd`` command line: ``csd scene``, ``csd train``, ``csd play``, ``csd profile``, ``csd eval``.

Training flags are generated from :class:`csd.config.TrainConfig`; ``--config FILE`` (a JSON file
such as a run's ``config.json``) supplies a base that the presets and the flags given on the command line override
(:func:`csd.config.resolve`).
``--resume CKPT`` starts from the checkpoint's own config instead, which a flag may change only where
that is safe (``train.runner.RESUMABLE``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
from pathlib import Path

from csd import config as C


def _scene(args: argparse.Namespace) -> None:
    if args.scene_command == "import":
        from tools.robot_import import ImportOptions, import_robot

        fields = {f.name for f in dataclasses.fields(ImportOptions)}
        opts = ImportOptions(**{k: v for k, v in vars(args).items() if k in fields and v is not None})
        # The command that regenerates the module, as run from robots/'s source files, wherever they were.
        words = [Path(w).name if w == args.file else w for w in args.words[2:]]
        if "--out" in words:
            del words[words.index("--out"):words.index("--out") + 2]
        command = shlex.join(["csd", "scene", "import", *words])
        for path in import_robot(args.file, args.name, opts, command, out=args.out):
            print(f"wrote {path}")
    elif args.scene_command == "author":
        from tools.usd_author import author

        for path in author(robot=args.robot, out=args.out):
            print(f"wrote {path}")
    else:
        from csd.checks import check_device
        from csd.env.scene import Scene, describe

        check_device(args.device, "--device")
        scene = Scene(C.SceneConfig(robot=args.robot, usd=args.usd or ""), world_count=args.worlds, device=args.device)
        print(describe(scene))


def _train(args: argparse.Namespace) -> None:
    from train.checkpoint import read_checkpoint, run_config
    from train.runner import train

    # Only the flags on the command line are given; of a --config file, the fields it overrides its own variant's
    # preset in (on a resume, where no preset applies, every field it states, so that a refusal names the file).
    given = dict.fromkeys(C.given_fields(C.TrainConfig, args), C.COMMAND_LINE)
    if args.config:
        base = C.load(C.TrainConfig, args.config)
        from_file = (C.stated_fields(C.TrainConfig, json.loads(Path(args.config).read_text())) if args.resume
                     else C.overrides_of(base))
        given = dict.fromkeys(from_file, str(args.config)) | given
    elif args.resume:
        # Where the run goes on, and on which device, is the resume's: its own directory, the device auto resolves.
        base = dataclasses.replace(run_config(read_checkpoint(args.resume, resumable=True), args.resume), run_dir="",
                                   device="auto")
    else:
        base = None
    cfg = C.from_args(C.TrainConfig, args, base)
    run_dir = train(cfg, resume=args.resume, given=given, verbose=args.verbose)
    print(f"run directory: {run_dir}")


def _play(args: argparse.Namespace) -> None:
    from train.play import play

    play(C.from_args(C.PlayConfig, args))


def _profile(args: argparse.Namespace) -> None:
    from train.profiling import run_from_args

    run_from_args(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="csd", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    scene = sub.add_parser("scene", help="import a robot, author its USD, or load it into Newton and describe it")
    scene_sub = scene.add_subparsers(dest="scene_command", required=True)
    author = scene_sub.add_parser("author", help="write the robot and scene USD from the robot's data")
    author.add_argument("--robot", default="anymal_c", help="robot name (default: anymal_c)")
    author.add_argument("--out", default=None, help="output folder (default: robots/)")
    author.set_defaults(func=_scene)
    imp = scene_sub.add_parser("import", help="a quadruped's URDF or MJCF as a robot of robots/: its data module "
                               "and authored USD")
    imp.add_argument("file", help="the robot's .urdf or MJCF .xml")
    imp.add_argument("--name", required=True, help="the robot's name (its module robots/NAME.py, --robot NAME)")
    imp.add_argument("--out", default=None, help="output folder (default: robots/)")
    for name, kind, text in (
            ("licence", str, "the file's licence (required: a URDF or MJCF does not say)"),
            ("revision", str, "the file's revision, e.g. its repository's commit (default: its sha256)"),
            ("kp", float, "PD stiffness [N·m/rad] of every joint (required)"),
            ("kd", float, "PD damping [N·m·s/rad] of every joint (required)"),
            ("velocity-limit", float, "[rad/s] every joint's, where the file gives none (MJCF)"),
            ("effort-limit", float, "[N·m] every joint's, instead of the file's"),
            ("saturation-effort", float, "[N·m] the DC motor's torque at rest (default: its effort limit)"),
            ("armature", float, "[kg·m²] every joint's, instead of the file's"),
            ("keyframe", str, "the MJCF keyframe to stand in (default: its first)"),
            ("action-scale", float, "[rad per unit action] (default: 0.5)"),
            ("spawn-height", float, "[m] base height at a reset (default: touch-down + 0.05)"),
            ("base-height-target", float, "[m] what the base_height term pulls towards (default: the spawn height)"),
            ("ground-friction", float, "friction of the robot's colliders and the ground (default: 1.0)")):
        imp.add_argument(f"--{name}", type=kind, default=None, help=text)
    imp.add_argument("--stance", type=float, nargs=12, default=None, metavar="Q",
                     help="[rad] the nominal stance, legs front left, front right, hind left, hind right, each from "
                          "the body outwards (default: the MJCF keyframe)")
    imp.set_defaults(func=_scene)
    info = scene_sub.add_parser("info", help="load the scene and print bodies, joints, masses, joint order")
    info.add_argument("--robot", default="anymal_c", help="robot name (default: anymal_c)")
    info.add_argument("--usd", default=None, help="scene USD (default: the robot's committed scene)")
    info.add_argument("--worlds", type=int, default=1, help="number of worlds (default: 1)")
    info.add_argument("--device", default="cpu", help="warp device (default: cpu)")
    info.set_defaults(func=_scene)

    tr = sub.add_parser("train", help="train a skill-conditioned policy and its encoder")
    tr.add_argument("--config", default=None, help="JSON config file to start from (flags override it)")
    from train.runner import RESUMABLE

    tr.add_argument("--resume", default=None, help="checkpoint to resume from, with its run's config, which only "
                    f"{', '.join(C.flag(n) for n in RESUMABLE)} may change")
    tr.add_argument("--verbose", action="store_true", help="also print the networks (always in <run>/networks.txt)")
    C.add_arguments(tr, C.TrainConfig)
    tr.set_defaults(func=_train)

    pl = sub.add_parser("play", help="watch and steer a policy's skills live: in the browser (viser), a desktop "
                        "window (gl), a USD file (usd)")
    C.add_arguments(pl, C.PlayConfig)
    pl.set_defaults(func=_play)

    prof = sub.add_parser("profile", help="env throughput vs raw Newton stepping, per stage and per kernel")
    from tools.profile import add_arguments as add_profile_arguments

    add_profile_arguments(prof)
    prof.set_defaults(func=_profile)

    from train.evaluation.cli import add_parser as add_eval_parser

    add_eval_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.words = list(sys.argv[1:] if argv is None else argv)
    import warp as wp

    # Keep stdout for the command's own output (tables, JSON): Warp reports every module load there.
    wp.config.log_level = wp.LOG_WARNING
    try:
        args.func(args)
    except (ValueError, OSError, FloatingPointError) as e:  # OSError: a file that cannot be read or written
        print(f"csd: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # SIGINT or SIGTERM, after the checkpoint (train.signals.Stopped)
        return getattr(e, "exit_code", 130)
    return 0


if __name__ == "__main__":
    sys.exit(main())
