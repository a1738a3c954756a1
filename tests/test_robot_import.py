"""Every robot of robots/ against its source file as Newton's own importer reads it, ``csd scene import`` and its
refusals, and each robot standing at its defaults."""

from __future__ import annotations

import math
import re
import shlex
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
import warp as wp

import newton
from csd.config import EnvConfig, SceneConfig, TrainConfig, with_robot_defaults
from csd.env.anymal import AnymalEnv
from kernels.layout import FOOT_GROUP0, FOOT_GROUPS
from robots import ANYMAL_C, ROBOTS, USD_DIR, get_robot
from tools.robot_import import ImportOptions, read_robot
from train.cli import main

SOURCES = {"anymal_c": "anymal_c/anymal.urdf", "anymal_d": "anymal_d/anymal.urdf", "go2": "go2/go2.xml"}
"""Each robot's source file under $CSD_TEST_SHARED."""
STANCE_C = tuple(map(str, ANYMAL_C.nominal_q))


def source_file(shared_dir: Path, robot: str) -> Path:
    path = shared_dir / SOURCES[robot]
    if not path.is_file():
        pytest.skip(f"source file not found at {path} (set CSD_TEST_SHARED)")
    return path


def load_source(path: Path) -> newton.Model:
    """The file as Newton's own importer reads it (fixed joints collapsed, colliders massless)."""
    b = newton.ModelBuilder()
    b.default_shape_cfg.density = 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if path.suffix == ".urdf":
            b.add_urdf(str(path), floating=True, collapse_fixed_joints=True, enable_self_collisions=False)
        else:
            b.add_mjcf(str(path), floating=True, parse_visuals=False, parse_meshes=False, parse_sites=False)
    return b.finalize(device="cpu")


def load_usd(path: Path) -> newton.Model:
    b = newton.ModelBuilder()
    b.default_shape_cfg.density = 0.0
    b.add_usd(str(path), enable_self_collisions=False)
    return b.finalize(device="cpu")


def names(labels) -> dict[str, int]:
    return {label.rsplit("/", 1)[-1]: i for i, label in enumerate(labels)}


def body_positions(model: newton.Model, q_by_name: dict[str, float]) -> dict[str, np.ndarray]:
    """Body origins [m] with the base at the world origin, unrotated, and the given joint angles."""
    q = np.zeros(model.joint_coord_count, np.float32)
    starts = model.joint_q_start.numpy()
    for j, t in enumerate(model.joint_type.numpy()):
        if t == int(newton.JointType.FREE):
            q[starts[j] + 6] = 1.0
    joints = names(model.joint_label)
    for name, value in q_by_name.items():
        q[starts[joints[name]]] = value
    state = model.state()
    newton.eval_fk(model, wp.array(q, device="cpu"), model.joint_qd, state)
    body_q = state.body_q.numpy()
    return {name: body_q[i, :3] for name, i in names(model.body_label).items()}


@pytest.mark.parametrize("robot", sorted(SOURCES))
def test_authored_usd_matches_the_source(robot, shared_dir):
    """Total mass to 1e-6 kg and body positions at 100 random joint configurations to 1e-5 m."""
    source = load_source(source_file(shared_dir, robot))
    ours = load_usd(USD_DIR / f"{robot}.usda")
    assert float(ours.body_mass.numpy().sum()) == pytest.approx(float(source.body_mass.numpy().sum()), abs=1e-6)
    spec = get_robot(robot)
    assert set(names(ours.body_label)) == set(names(source.body_label)) == {b.name for b in spec.bodies}
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(100):
        q = {}
        for name in spec.joint_order:
            j = spec.joint(name)
            q[name] = float(rng.uniform(max(j.lower, -math.pi), min(j.upper, math.pi)))
        a, b = body_positions(ours, q), body_positions(source, q)
        worst = max(worst, max(float(np.abs(a[n] - b[n]).max()) for n in a))
    assert worst < 1e-5


@pytest.mark.parametrize("robot", ["anymal_d", "go2"])
def test_committed_files_are_what_the_import_writes(robot, shared_dir, tmp_path):
    """The module's docstring holds the command that wrote it: run again, it writes the same three files."""
    source = source_file(shared_dir, robot)
    (line,) = (x for x in (USD_DIR / f"{robot}.py").read_text().splitlines() if x.startswith("    csd scene import"))
    words = shlex.split(line)
    assert words[:4] == ["csd", "scene", "import", source.name]
    assert main(["scene", "import", str(source), *words[4:], "--out", str(tmp_path)]) == 0
    for name in (f"{robot}.py", f"{robot}.usda", f"{robot}_scene.usda"):
        assert (tmp_path / name).read_text() == (USD_DIR / name).read_text(), name


def test_import_reproduces_the_hand_authored_anymal_c(shared_dir):
    """The ANYmal-C's 13 bodies were merged by hand about each merged COM (table D of its reference): the
    importer's merge gives the same masses, COMs, inertias and frames."""
    r = read_robot(source_file(shared_dir, "anymal_c"), "anymal_c",
                   ImportOptions(licence="BSD-3", kp=150, kd=5, saturation_effort=120, armature=0.06,
                                 stance=ANYMAL_C.nominal_q))
    assert [b.name for b in r.bodies] == [b.name for b in ANYMAL_C.bodies] and r.joint_order == ANYMAL_C.joint_order
    for a, c in zip(r.bodies, ANYMAL_C.bodies, strict=True):
        np.testing.assert_allclose([a.mass, *a.com, *a.pos], [c.mass, *c.com, *c.pos], atol=1e-6, err_msg=a.name)
        np.testing.assert_allclose(a.inertia, c.inertia, atol=1e-6, err_msg=a.name)
    for a, c in zip(r.joints, ANYMAL_C.joints, strict=True):
        np.testing.assert_allclose(a.pos0, c.pos0, atol=1e-6, err_msg=a.name)
        # q and -q are one rotation
        assert min(np.abs(np.subtract(a.rot0_wxyz, c.rot0_wxyz)).max(),
                   np.abs(np.add(a.rot0_wxyz, c.rot0_wxyz)).max()) < 1e-6, a.name
        assert (a.parent, a.child, a.axis_sign) == (c.parent, c.child, c.axis_sign)
    assert r.touchdown_height == pytest.approx(ANYMAL_C.touchdown_height, abs=1e-5)
    assert r.drives == ANYMAL_C.drives


def test_an_mjcf_stands_in_its_keyframe_with_its_actuators_torques(shared_dir):
    """Newton's MJCF importer ignores keyframes and gives the joints 1e6 limits; the mujoco package reads both."""
    r = read_robot(source_file(shared_dir, "go2"), "go2", ImportOptions(licence="BSD-3", kp=20, kd=1, velocity_limit=30))
    assert r.nominal_q == (0.0, 0.9, -1.8) * 4  # the file's keyframe "home"
    assert [d.effort_limit for d in r.drives] == [23.7, 23.7, 45.43] * 4
    with pytest.raises(ValueError, match="no keyframe 'crouch'"):
        read_robot(source_file(shared_dir, "go2"), "go2",
                   ImportOptions(licence="BSD-3", kp=20, kd=1, velocity_limit=30, keyframe="crouch"))


URDF_TWO_JOINTS = """<robot name="arm">
  <link name="base"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="a"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="5"/></joint>
  <joint name="j2" type="revolute"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="10" velocity="5"/></joint>
</robot>
"""


@pytest.mark.parametrize("case", ["malformed_urdf", "malformed_mjcf", "two_joints", "no_gains", "no_velocity",
                                  "no_licence", "bad_suffix"])
def test_import_refuses_in_one_line_and_writes_nothing(case, tmp_path, shared_dir, capsys):
    files = {"malformed_urdf": ("bad.urdf", "<robot name='x'><link name="),
             "malformed_mjcf": ("bad.xml", "<mujoco><worldbody><body name='b'>"),
             "two_joints": ("arm.urdf", URDF_TWO_JOINTS), "bad_suffix": ("robot.sdf", URDF_TWO_JOINTS)}
    flags = ["--licence", "BSD-3", "--kp", "20", "--kd", "1", "--velocity-limit", "30"]
    if case in files:
        path = tmp_path / files[case][0]
        path.write_text(files[case][1])
    else:
        path = source_file(shared_dir, "go2")
        drop = {"no_gains": "--kp", "no_velocity": "--velocity-limit", "no_licence": "--licence"}[case]
        i = flags.index(drop)
        del flags[i:i + 2]
    out = tmp_path / "out"
    assert main(["scene", "import", str(path), "--name", "robot", "--out", str(out), *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("csd: error:") and path.name in err, err
    expected = {"two_joints": "2 revolute joints", "no_gains": "--kp", "no_velocity": "--velocity-limit",
                "no_licence": "--licence", "bad_suffix": "neither a URDF"}.get(case, "cannot read")
    assert expected in err
    assert not out.exists()


def test_every_robot_is_a_valid_spec():
    assert set(ROBOTS) == {"anymal_c", "anymal_d", "go2"}
    go2 = get_robot("go2")
    efforts = {name: go2.drive(name).effort_limit for name in go2.joint_order}
    assert efforts["FL_calf_joint"] == 45.43 and efforts["FL_hip_joint"] == efforts["RR_thigh_joint"] == 23.7
    assert [leg.name for leg in go2.legs] == ["FL", "FR", "RL", "RR"] and go2.legs[0].foot == "FL"
    with pytest.raises(ValueError, match="needs one collider named 'toe'"):
        ANYMAL_C.__class__(**{**vars(ANYMAL_C), "legs": tuple(
            leg.__class__(**{**vars(leg), "foot": "toe"}) for leg in ANYMAL_C.legs)})


def test_robot_defaults_fill_only_what_was_not_given():
    go2 = get_robot("go2")
    cfg = TrainConfig(env=EnvConfig(scene=SceneConfig(robot="go2"), spawn_height=0.5))
    out = with_robot_defaults(cfg, given={"env.spawn_height"})
    assert out.env.spawn_height == 0.5 and out.env.control.kp == go2.uniform("kp")
    assert out.env.control.action_scale == go2.action_scale and out.env.base_height_target == go2.base_height_target
    assert with_robot_defaults(TrainConfig(), given=()) == TrainConfig()  # the ANYmal-C's are the defaults


@pytest.mark.slow
@pytest.mark.parametrize("robot", sorted(SOURCES))
def test_stands_at_its_defaults(robot):
    """2 s of zero actions: the base within 10 % of its touch-down height, four feet down and nothing else."""
    cfg = with_robot_defaults(TrainConfig(env=EnvConfig(num_envs=1, scene=SceneConfig(robot=robot))), given=()).env
    env = AnymalEnv(cfg, device="cpu")
    zeros = torch.zeros(1, env.num_actions)
    for _ in range(round(2.0 / env.dt)):
        _, _, done, _ = env.step(zeros)
        assert not done.any()
    height = float(wp.to_torch(env.d.joint_q)[0, 2])
    touchdown = get_robot(robot).touchdown_height
    assert abs(height - touchdown) < 0.1 * touchdown, (height, touchdown)
    force = env.scene.contact_force.numpy()[0]
    assert (force[list(FOOT_GROUPS)] > cfg.contact_threshold).all(), force
    assert (force[:FOOT_GROUP0] == 0.0).all(), force


def test_a_checkpoint_from_before_robots_were_data_loads_as_the_anymal_c():
    from train.checkpoint import read_checkpoint, run_config

    path = Path(__file__).resolve().parent / "data" / "anymal_model_1.pt"
    loaded = read_checkpoint(path)
    loaded["config"]["env"]["scene"].pop("robot", None)
    assert run_config(loaded, path).env.scene.robot == "anymal_c"


@pytest.mark.slow
def test_train_eval_and_play_the_go2(tmp_path, capsys):
    """A run names its robot and takes the robot's own values where no flag gives them; eval and play build it."""
    import json

    run = tmp_path / "run"
    small = ["--num-steps-per-env", "4", "--episode-length", "10", "--actor-hidden", "16", "--critic-hidden", "16",
             "--encoder-hidden", "16"]
    assert main(["train", "--robot", "go2", "--device", "cpu", "--num-envs", "2", "--iterations", "1",
                 "--kd", "3", "--run-dir", str(run), *small]) == 0
    env = json.loads((run / "config.json").read_text())["env"]
    go2 = get_robot("go2")
    assert env["scene"]["robot"] == "go2" and env["control"]["kp"] == go2.uniform("kp")
    assert env["control"]["kd"] == 3.0 and env["control"]["action_scale"] == go2.action_scale
    assert env["spawn_height"] == go2.spawn_height and env["base_height_target"] == go2.base_height_target
    checkpoint = str(run / "model_1.pt")
    capsys.readouterr()
    assert main(["eval", "speed", "--checkpoint", checkpoint, "--device", "cpu", "--trajectories", "2",
                 "--steps", "5", "--out", str(tmp_path / "eval")]) == 0
    assert "speed of the go2" in capsys.readouterr().out
    assert json.loads((tmp_path / "eval" / "speed.json").read_text())["robot"] == "go2"
    assert main(["play", "--checkpoint", checkpoint, "--viewer", "null", "--steps", "3", "--device", "cpu",
                 "--num-envs", "2"]) == 0
    assert "csd play: go2, ours 2-D, model_1.pt, iteration 1: 3 steps" in capsys.readouterr().out
    assert main(["play", "--checkpoint", checkpoint, "--viewer", "null", "--robot", "anymal_d"]) == 2
    assert "trained the go2" in capsys.readouterr().err


@pytest.mark.parametrize("command", [["speed"], ["coverage"], ["goal"], ["export"]])
def test_eval_refuses_a_robot_the_checkpoint_did_not_train(tmp_path, capsys, command):
    """--robot on eval names the robot a checkpoint must have trained; another, or an unknown one, stops the
    command before it writes anything."""
    checkpoint = str(Path(__file__).resolve().parent / "data" / "anymal_model_1.pt")
    out = tmp_path / "out"
    for robot, message in (("go2", "--robot go2: .* trained the anymal_c"), ("spot", "--robot spot: unknown robot")):
        assert main(["eval", *command, "--checkpoint", checkpoint, "--device", "cpu", "--robot", robot,
                     "--out", str(out)]) == 2
        assert re.search(message, capsys.readouterr().err)
        assert not out.exists()
    pointmass = str(Path(__file__).resolve().parent / "data" / "pointmass_model_2.pt")
    assert main(["eval", "speed", "--checkpoint", pointmass, "--device", "cpu", "--robot", "go2",
                 "--out", str(out)]) == 2
    assert "is a pointmass run, which has no robot" in capsys.readouterr().err


def test_eval_runs_with_the_robot_its_checkpoint_trained(tmp_path, capsys):
    checkpoint = str(Path(__file__).resolve().parent / "data" / "anymal_model_1.pt")
    assert main(["eval", "speed", "--checkpoint", checkpoint, "--device", "cpu", "--robot", "anymal_c",
                 "--trajectories", "2", "--steps", "3", "--out", str(tmp_path / "out")]) == 0
    assert "speed of the anymal_c" in capsys.readouterr().out
