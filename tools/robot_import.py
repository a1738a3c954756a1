"""``csd scene import``: a quadruped's URDF or MJCF, read by Newton's own importers, as a robot of ``robots/``.

The file is loaded with ``add_urdf`` / ``add_mjcf`` without collapsing fixed joints, and with shape density 0
(a link without an inertial gets no mass from its colliders). Each moving body then merges its fixed children
here, inertia about the merged centre of mass (Newton 1.8's ``collapse_fixed_joints`` shifts each child's inertia
to the child frame's origin instead). What Newton reads as limits of 1e6 (MJCF joints) is read from the file's
actuators through the ``mujoco`` package, which also gives its keyframes (Newton's MJCF importer ignores them).
Sites are not parsed, and no drive is authored: a position actuator does not become a second PD beside csd's.

Legs are found by structure: four chains of three revolute joints from the base, ordered front left, front right,
hind left, hind right by where their first joint sits; a leg's foot is the sphere of its last body farthest from
its knee. What the file does not say (a velocity limit, the gains, the licence, a stance where it has no keyframe)
comes from flags, or the import stops naming it. Nothing is written until everything has been read and checked.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robots import USD_DIR, Body, Collision, Drive, Joint, Leg, Robot, Source, usd_files
from tools.rotations import matrix_to_quat, quat_xyzw_to_matrix
from tools.usd_author import robot_usd_texts

UNLIMITED = 1e5
"""Newton's importers give 1e6 where a file sets no effort or velocity limit: anything above this is none."""
SPAWN_CLEARANCE = 0.05
"""[m] a reset drops the robot from this far above its touch-down height, as Isaac Lab's ANYmal configs do
(0.6 m against 0.549 m)."""
NUM_LEGS, JOINTS_PER_LEG = 4, 3


@dataclass(frozen=True)
class ImportOptions:
    """What the file may not say. ``None``: take the file's value, or stop where it has none."""

    licence: str | None = None
    revision: str | None = None
    velocity_limit: float | None = None
    effort_limit: float | None = None
    saturation_effort: float | None = None
    kp: float | None = None
    kd: float | None = None
    armature: float | None = None
    stance: tuple[float, ...] | None = None
    keyframe: str | None = None
    action_scale: float = 0.5
    spawn_height: float | None = None
    base_height_target: float | None = None
    ground_friction: float = 1.0


def _fail(path: Path, msg: str) -> ValueError:
    return ValueError(f"{path}: {msg}")


def _f32(v) -> float:
    """A value Newton holds in float32, as the shortest decimal that gives that float32 back (the file's text)."""
    return float(str(np.float32(v)))


def _r(v) -> float:
    """A value computed here in float64 from float32 inputs, to the 12 digits that mean anything."""
    return float(f"{float(v):.12g}")


def _tf(t) -> np.ndarray:
    """Newton transform (p, q xyzw) → 4×4."""
    m = np.eye(4)
    m[:3, :3] = quat_xyzw_to_matrix(t[3:7])
    m[:3, 3] = [float(v) for v in t[:3]]
    return m


def _pose(m: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(position, quaternion wxyz) of a 4×4, rounded off below 1e-12 so that the text is stable."""
    clean = lambda v: tuple(0.0 if abs(x) < 1e-12 else _r(x) for x in v)  # noqa: E731
    return clean(m[:3, 3]), clean(matrix_to_quat(m[:3, :3]))


def _x_to(axis: np.ndarray) -> np.ndarray:
    """A rotation taking +X to the unit ``axis``: 180° about Y for -X (the ANYmal-C's convention)."""
    x = np.array([1.0, 0.0, 0.0])
    c = float(axis @ x)
    if c < -1.0 + 1e-9:
        return np.diag([-1.0, 1.0, -1.0])
    v = np.cross(x, axis)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def _load(path: Path):
    """Newton's builder of the file, fixed joints kept; a ValueError names the file where Newton cannot read it."""
    import newton

    b = newton.ModelBuilder()
    b.default_shape_cfg.density = 0.0
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # visual meshes that are not there: csd reads colliders only
            if path.suffix == ".urdf":
                b.add_urdf(str(path), floating=True, collapse_fixed_joints=False, enable_self_collisions=False)
            else:
                b.add_mjcf(str(path), floating=True, parse_visuals=False, parse_meshes=False, parse_sites=False,
                           enable_self_collisions=False)
    except Exception as e:  # the importers raise whatever their parser does
        raise _fail(path, f"Newton cannot read it: {type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}") from e
    return b


def _mjcf_model(path: Path):
    """The MJCF compiled by the ``mujoco`` package without its meshes (visual only, and maybe not there)."""
    import mujoco

    spec = mujoco.MjSpec.from_file(str(path))
    for g in list(spec.geoms):
        if g.type == mujoco.mjtGeom.mjGEOM_MESH:
            spec.delete(g)
    for m in list(spec.meshes):
        spec.delete(m)
    return spec.compile()


def _actuator_limits(path: Path) -> dict[str, float]:
    """{joint: torque limit [N·m]} from an MJCF's actuators: a motor's control range times its gear where it has
    no force range; a position actuator's force range (its control range is an angle)."""
    import mujoco

    m = _mjcf_model(path)
    out = {}
    for a in range(m.nu):
        if m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_JOINT:
            continue
        joint = m.joint(int(m.actuator_trnid[a, 0])).name
        if m.actuator_forcelimited[a]:
            out[joint] = float(np.max(np.abs(m.actuator_forcerange[a])))
        elif m.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE and m.actuator_ctrllimited[a]:
            out[joint] = float(np.max(np.abs(m.actuator_ctrlrange[a])) * abs(m.actuator_gear[a, 0]))
    return out


def _keyframe(path: Path, name: str | None) -> tuple[str, dict[str, float]]:
    """(name, {joint: angle}) of an MJCF keyframe (the first where ``name`` is None)."""
    m = _mjcf_model(path)
    if m.nkey == 0:
        raise _fail(path, "has no keyframe to stand in: pass --stance (12 angles, canonical leg order)")
    names = [m.key(k).name for k in range(m.nkey)]
    k = 0 if name is None else names.index(name) if name in names else -1
    if k < 0:
        raise _fail(path, f"has no keyframe {name!r}; it has {names}")
    q = m.key_qpos[k]
    return names[k], {m.joint(j).name: float(q[m.jnt_qposadr[j]]) for j in range(m.njnt)}


def read_robot(path: str | Path, name: str, opts: ImportOptions) -> Robot:
    """The robot of a URDF or MJCF file (see the module's docstring); a ValueError in one line names what stops it."""
    import newton

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"robot file {path} does not exist")
    if path.suffix not in (".urdf", ".xml"):
        raise _fail(path, "is neither a URDF (.urdf) nor an MJCF (.xml) file")
    if not re.fullmatch(r"[a-z][a-z0-9_]*", name):
        raise ValueError(f"--name {name!r}: a robot's name is a Python identifier in lower case (it names its module)")
    b = _load(path)
    labels = [label.rsplit("/", 1)[-1] for label in b.body_label]
    jlabels = [label.rsplit("/", 1)[-1] for label in b.joint_label]
    J = newton.JointType
    revolute = [j for j, t in enumerate(b.joint_type) if t == J.REVOLUTE]
    other = [jlabels[j] for j, t in enumerate(b.joint_type) if t not in (J.REVOLUTE, J.FIXED, J.FREE)]
    if other:
        raise _fail(path, f"joints {other} are neither revolute nor fixed; csd drives revolute joints only")
    if len(revolute) != NUM_LEGS * JOINTS_PER_LEG or sum(t == J.FREE for t in b.joint_type) != 1:
        raise _fail(path, f"has {len(revolute)} revolute joints; csd drives a quadruped's {NUM_LEGS * JOINTS_PER_LEG} "
                          f"({NUM_LEGS} legs of {JOINTS_PER_LEG}) on one floating base")

    # Every link belongs to the body of its nearest ancestor that a moving joint (or none) attaches.
    joint_of = {b.joint_child[j]: j for j in range(b.joint_count)}
    owner: dict[int, int] = {}

    def owner_of(link: int) -> int:
        if link not in owner:
            j = joint_of[link]
            owner[link] = owner_of(b.joint_parent[j]) if b.joint_type[j] == J.FIXED else link
        return owner[link]

    for link in range(b.body_count):
        owner_of(link)
    model = b.finalize(device="cpu")
    world = _fk(model, {})
    base = b.joint_child[next(j for j, t in enumerate(b.joint_type) if t == J.FREE)]

    # Legs: chains of three revolute joints from the base.
    children: dict[int, list[int]] = {}
    for j in revolute:
        children.setdefault(owner[b.joint_parent[j]], []).append(j)
    legs = []
    for first in children.get(base, []):
        chain = [first]
        while len(chain) < JOINTS_PER_LEG and len(children.get(b.joint_child[chain[-1]], [])) == 1:
            chain.append(children[b.joint_child[chain[-1]]][0])
        if len(chain) != JOINTS_PER_LEG or children.get(b.joint_child[chain[-1]]):
            raise _fail(path, f"the limb from joint {jlabels[first]} is not a chain of {JOINTS_PER_LEG} revolute joints")
        legs.append(chain)
    if len(legs) != NUM_LEGS:
        raise _fail(path, f"has {len(legs)} limbs on its base; csd drives {NUM_LEGS} legs")
    hip_xy = [(world[b.joint_child[c[0]]])[:2, 3] for c in legs]
    if len({(x > 0, y > 0) for x, y in hip_xy}) != NUM_LEGS:
        raise _fail(path, "its legs' first joints are not one in each quadrant (front/hind × left/right) of the base")
    # Canonical order: front before hind, left before right.
    legs.sort(key=lambda c: (world[b.joint_child[c[0]]][0, 3] < 0, world[b.joint_child[c[0]]][1, 3] < 0))
    moving = [base] + [b.joint_child[j] for c in legs for j in c]

    bodies = [_merge(b, world, owner, body, labels) for body in moving]
    foot_names, by_body = [], {body.name: body for body in bodies}
    for chain in legs:
        shank = by_body[labels[b.joint_child[chain[-1]]]]
        spheres = [k for k, c in enumerate(shank.collisions) if c.kind == "sphere"]
        if not spheres:
            raise _fail(path, f"the last body {shank.name} of the leg from {jlabels[chain[0]]} has no sphere "
                              "collider to stand on")
        k = max(spheres, key=lambda k: np.linalg.norm(shank.collisions[k].pos))
        foot = shank.collisions[k]
        foot_name = foot.name or "foot"
        cols = list(shank.collisions)
        cols[k] = dataclasses.replace(foot, name=foot_name)
        by_body[shank.name] = dataclasses.replace(shank, collisions=tuple(cols))
        foot_names.append(foot_name)
    bodies = [by_body[body.name] for body in bodies]

    joints, drives = [], []
    limits = _actuator_limits(path) if path.suffix == ".xml" else {}
    for chain in legs:
        for j in chain:
            joints.append(_joint(b, world, owner, j, labels, jlabels, path))
            drives.append(_drive(b, j, jlabels[j], limits, opts, path))
    leg_specs = []
    for chain, foot in zip(legs, foot_names, strict=True):
        names = [jlabels[j] for j in chain]
        prefix = re.match(r"[A-Za-z0-9]+(?=[_-])", names[0])
        leg_name = prefix.group(0) if prefix and all(n.startswith(prefix.group(0)) for n in names) else names[0]
        hip, thigh, shank = (labels[b.joint_child[j]] for j in chain)
        leg_specs.append(Leg(leg_name, hip, thigh, shank, tuple(names), foot))

    order = [j.name for j in joints]
    stance = _stance(path, order, opts)
    touchdown = _touchdown(model, leg_specs, stance, by_body)
    spawn = opts.spawn_height if opts.spawn_height is not None else round(touchdown + SPAWN_CLEARANCE, 5)
    if opts.licence is None:
        raise _fail(path, "says nothing of its licence: pass --licence (e.g. 'BSD-3-Clause, ANYbotics AG')")
    revision = opts.revision or "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()
    return Robot(
        name=name, bodies=tuple(bodies), joints=tuple(joints), legs=tuple(leg_specs), drives=tuple(drives),
        nominal_q=tuple(stance), touchdown_height=round(touchdown, 5), spawn_height=spawn,
        base_height_target=opts.base_height_target if opts.base_height_target is not None else spawn,
        action_scale=opts.action_scale, ground_friction=opts.ground_friction,
        source=Source(path.name, revision, opts.licence),
    )


def _merge(b, world, owner, body: int, labels) -> Body:
    """``body`` with the links fixed to it merged: mass, COM and inertia about the merged COM, in its frame."""
    import newton

    inv = np.linalg.inv(world[body])
    members = [link for link in range(b.body_count) if owner[link] == body]
    masses, coms, tensors = [], [], []
    for link in members:
        rel = inv @ world[link]
        masses.append(float(b.body_mass[link]))
        coms.append((rel @ np.array([*map(float, b.body_com[link]), 1.0]))[:3])
        r = rel[:3, :3]
        tensors.append(r @ np.array(b.body_inertia[link], dtype=np.float64).reshape(3, 3) @ r.T)
    mass = sum(masses)
    com = sum(m * c for m, c in zip(masses, coms, strict=True)) / mass if mass > 0 else np.zeros(3)
    inertia = np.zeros((3, 3))
    for m, c, t in zip(masses, coms, tensors, strict=True):
        d = c - com
        inertia += t + m * (d @ d * np.eye(3) - np.outer(d, d))
    kinds = {int(newton.GeoType.BOX): "box", int(newton.GeoType.SPHERE): "sphere",
             int(newton.GeoType.CYLINDER): "cylinder", int(newton.GeoType.CAPSULE): "capsule"}
    collisions = []
    for s in range(b.shape_count):
        if owner[b.shape_body[s]] != body or not (int(b.shape_flags[s]) & int(newton.ShapeFlags.COLLIDE_SHAPES)):
            continue
        kind = kinds.get(int(b.shape_type[s]))
        if kind is None:
            raise ValueError(f"collider {b.shape_label[s]} of {labels[body]} is a {newton.GeoType(int(b.shape_type[s])).name}"
                             "; csd's scene takes boxes, spheres, cylinders and capsules")
        pos, quat = _pose(inv @ world[b.shape_body[s]] @ _tf(b.shape_transform[s]))
        scale = [_f32(v) for v in b.shape_scale[s]]
        label = b.shape_label[s].rsplit("/", 1)[-1]
        name = label if re.fullmatch(r"[A-Za-z][A-Za-z0-9]*", label) and not label.startswith("shape") else ""
        if kind == "box":
            collisions.append(Collision("box", labels[b.shape_body[s]], pos, quat, size=tuple(_r(2 * v) for v in scale),
                                        name=name))
        else:
            collisions.append(Collision(kind, labels[b.shape_body[s]], pos, quat, radius=scale[0],
                                        length=0.0 if kind == "sphere" else _r(2 * scale[1]), name=name))
    ixx, iyy, izz = inertia[0, 0], inertia[1, 1], inertia[2, 2]
    pos, quat = _pose(world[body])
    clean = lambda v: tuple(_r(x) for x in v)  # noqa: E731
    return Body(labels[body], _r(mass), clean(com), clean((ixx, iyy, izz, inertia[0, 1], inertia[0, 2], inertia[1, 2])),
                pos, quat, tuple(collisions))


def _joint(b, world, owner, j: int, labels, jlabels, path: Path) -> Joint:
    parent, child = b.joint_parent[j], b.joint_child[j]
    x_p = np.linalg.inv(world[owner[parent]]) @ world[parent] @ _tf(b.joint_X_p[j])
    x_c = _tf(b.joint_X_c[j])
    if np.linalg.norm(x_c[:3, 3]) > 1e-9:
        raise _fail(path, f"joint {jlabels[j]} sits off its child body's origin; csd's USD puts it at the origin")
    dof = b.joint_qd_start[j]
    axis = np.array([float(v) for v in b.joint_axis[dof]])
    axis /= np.linalg.norm(axis)
    align = np.eye(4)
    align[:3, :3] = _x_to(axis)
    pos0, rot0 = _pose(x_p @ align)
    _, rot1 = _pose(x_c @ align)
    lower, upper = _f32(b.joint_limit_lower[dof]), _f32(b.joint_limit_upper[dof])
    unlimited = lambda v: abs(v) > UNLIMITED  # noqa: E731
    return Joint(jlabels[j], labels[owner[parent]], labels[child], pos0, rot0, rot1,
                 -1 if axis[int(np.argmax(np.abs(axis)))] < 0 else 1,
                 -math.inf if unlimited(lower) else lower, math.inf if unlimited(upper) else upper)


def _drive(b, j: int, name: str, limits: dict[str, float], opts: ImportOptions, path: Path) -> Drive:
    dof = b.joint_qd_start[j]
    effort = opts.effort_limit or (float(b.joint_effort_limit[dof]) if b.joint_effort_limit[dof] < UNLIMITED
                                   else limits.get(name))
    if effort is None:
        raise _fail(path, f"gives no torque limit for joint {name}: pass --effort-limit")
    velocity = opts.velocity_limit or (float(b.joint_velocity_limit[dof]) if b.joint_velocity_limit[dof] < UNLIMITED
                                       else None)
    if velocity is None:
        raise _fail(path, f"gives no velocity limit for joint {name}: pass --velocity-limit [rad/s]")
    for flag in ("kp", "kd"):
        if getattr(opts, flag) is None:
            raise _fail(path, f"says nothing of the PD gains: pass --kp and --kd (choose them with python -m tools.gains)")
    armature = opts.armature if opts.armature is not None else float(b.joint_armature[dof])
    # Without a saturation torque the drive's curve starts at its limit, as Isaac Lab's Go2 DCMotorCfg has it.
    saturation = opts.saturation_effort or effort
    return Drive(_f32(saturation), _f32(effort), _f32(velocity), float(opts.kp), float(opts.kd), _f32(armature))


def _stance(path: Path, order: list[str], opts: ImportOptions) -> list[float]:
    if opts.stance is not None:
        if len(opts.stance) != len(order):
            raise ValueError(f"--stance: {len(opts.stance)} angles for {len(order)} joints ({', '.join(order)})")
        return [float(v) for v in opts.stance]
    if path.suffix != ".xml":
        raise _fail(path, f"gives no standing pose: pass --stance with 12 angles for {', '.join(order)}")
    _, q = _keyframe(path, opts.keyframe)
    return [_r(q[n]) for n in order]


def _fk(model, angles: dict[str, float]) -> list[np.ndarray]:
    """Each body's frame (4×4) with the floating base at the origin, unrotated, and the named joints at ``angles``."""
    import newton
    import warp as wp

    q = np.zeros(model.joint_coord_count, np.float32)
    q_start = model.joint_q_start.numpy()
    for j, (label, kind) in enumerate(zip(model.joint_label, model.joint_type.numpy(), strict=True)):
        if kind == int(newton.JointType.FREE):
            q[q_start[j] + 6] = 1.0
        elif label.rsplit("/", 1)[-1] in angles:
            q[q_start[j]] = angles[label.rsplit("/", 1)[-1]]
    state = model.state()
    newton.eval_fk(model, wp.array(q, device="cpu"), model.joint_qd, state)
    return [_tf(t) for t in state.body_q.numpy()]


def _touchdown(model, legs: list[Leg], stance: list[float], by_body: dict[str, Body]) -> float:
    """[m] the base height at which the lowest foot sphere touches the ground in the stance."""
    world = _fk(model, dict(zip([n for leg in legs for n in leg.joints], stance, strict=True)))
    bodies = {label.rsplit("/", 1)[-1]: i for i, label in enumerate(model.body_label)}
    lowest = []
    for leg in legs:
        c = next(c for c in by_body[leg.shank].collisions if c.name == leg.foot)
        centre = world[bodies[leg.shank]] @ np.array([*c.pos, 1.0])
        lowest.append(c.radius - centre[2])
    return float(max(lowest))


def module_text(robot: Robot, command: str) -> str:
    """The robot as a Python module of ``robots/`` (its value ``ROBOT``), exact to the last bit of every float."""
    def fmt(v, indent: int) -> str:
        pad = "    " * (indent + 1)
        if dataclasses.is_dataclass(v):
            fields = [f"{pad}{f.name}={fmt(getattr(v, f.name), indent + 1)}," for f in dataclasses.fields(v)
                      if f.default is dataclasses.MISSING or getattr(v, f.name) != f.default]
            return f"{type(v).__name__}(\n" + "\n".join(fields) + "\n" + "    " * indent + ")"
        if isinstance(v, tuple) and v and dataclasses.is_dataclass(v[0]):
            return "(\n" + "\n".join(f"{pad}{fmt(x, indent + 1)}," for x in v) + "\n" + "    " * indent + ")"
        if isinstance(v, float) and math.isinf(v):
            return "math.inf" if v > 0 else "-math.inf"
        return repr(v)

    s = robot.source
    head = (f'"""{robot.name} as data, imported from {s.file}.\n\nRevision: {s.revision}.\nLicence: {s.licence}.\n\n'
            f"Written by\n\n    {command}\n\nRegenerate it with that command rather than edit it; the USD beside it "
            'is authored from it.\n"""\n\n')
    body = fmt(robot, 0)
    imports = "import math\n\n" if "math.inf" in body else ""
    return (head + "from __future__ import annotations\n\n" + imports
            + "from robots.spec import Body, Collision, Drive, Joint, Leg, Robot, Source\n\n"
            + f"ROBOT = {body}\n")


def import_robot(path: str | Path, name: str, opts: ImportOptions, command: str, out: str | Path | None = None
                 ) -> list[Path]:
    """Read ``path`` (:func:`read_robot`) and write ``<name>.py``, ``<name>.usda`` and ``<name>_scene.usda`` into
    ``out`` (default ``robots/``); nothing is written unless all three are ready."""
    robot = read_robot(path, name, opts)
    out_dir = Path(out) if out is not None else USD_DIR
    robot_path, scene_path = usd_files(name, out_dir)
    texts = {out_dir / f"{name}.py": module_text(robot, command), **dict(zip(
        (robot_path, scene_path), robot_usd_texts(robot, robot_path.name), strict=True))}
    out_dir.mkdir(parents=True, exist_ok=True)
    for p, text in texts.items():
        p.write_text(text)
    return list(texts)
