"""Author a robot from ``robots/`` as a UsdPhysics articulation, and the scene stage that loads it.

``<robot>.usda`` holds the robot: the default prim ``/<robot>`` with one sibling Xform per rigid body
(pose at q = 0, base at the origin), its collision primitives below it, the revolute joints under
``/<robot>/joints`` and one physics material bound to every collider. ``<robot>_scene.usda`` holds
``/World`` with the PhysicsScene (gravity, 400 Hz), a ground plane with its material, and the robot
referenced in at ``/World/<robot>``.

Mass properties are authored twice, on purpose: ``physics:diagonalInertia`` + ``physics:principalAxes``
(the portable UsdPhysics form, from the eigen-decomposition of the tensor) and ``newton:inertia``
(the full tensor in double precision, which Newton prefers over the principal form).

The text written is a pure function of the robot data: regenerating gives identical files.
"""

from __future__ import annotations

import math
from pathlib import Path

import newton_usd_schemas  # noqa: F401  (registers Newton's API schemas, so the text does not depend on import order)
import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdPhysics, UsdShade

from robots import USD_DIR, Body, Collision, Robot, get_robot, usd_files
from tools.rotations import matrix_to_quat

PHYSICS_HZ = 400
GRAVITY = 9.81


def principal_inertia(inertia: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments [kg·m²] (ascending) and the principal-axes quaternion (w, x, y, z), w ≥ 0.

    ``inertia`` is (Ixx, Iyy, Izz, Ixy, Ixz, Iyz); the tensor equals R diag(moments) Rᵀ with R the
    rotation of the quaternion.
    """
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]], dtype=np.float64)
    moments, axes = np.linalg.eigh(tensor)
    # Eigenvectors are defined up to sign; make each one's largest component positive, then make the
    # frame right-handed, so that the quaternion is reproducible.
    for k in range(3):
        if axes[np.argmax(np.abs(axes[:, k])), k] < 0:
            axes[:, k] *= -1.0
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1.0
    q = matrix_to_quat(axes)
    return moments, q


def _quatf(q: tuple[float, ...] | np.ndarray) -> Gf.Quatf:
    return Gf.Quatf(float(q[0]), Gf.Vec3f(float(q[1]), float(q[2]), float(q[3])))


def _set_pose(prim: Usd.Prim, pos: tuple[float, ...], quat_wxyz: tuple[float, ...], scale=None) -> None:
    xf = UsdGeom.Xformable(prim)
    xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*pos))
    xf.AddOrientOp(UsdGeom.XformOp.PrecisionFloat).Set(_quatf(quat_wxyz))
    if scale is not None:
        xf.AddScaleOp(UsdGeom.XformOp.PrecisionFloat).Set(Gf.Vec3f(*scale))


def _collider(stage: Usd.Stage, path: Sdf.Path, c: Collision) -> Usd.Prim:
    if c.kind == "box":
        gprim = UsdGeom.Cube.Define(stage, path)
        gprim.CreateSizeAttr(1.0)
        _set_pose(gprim.GetPrim(), c.pos, c.quat_wxyz, scale=c.size)
    elif c.kind in ("cylinder", "capsule"):
        gprim = (UsdGeom.Cylinder if c.kind == "cylinder" else UsdGeom.Capsule).Define(stage, path)
        gprim.CreateRadiusAttr(c.radius)
        gprim.CreateHeightAttr(c.length)
        gprim.CreateAxisAttr(UsdGeom.Tokens.z)
        _set_pose(gprim.GetPrim(), c.pos, c.quat_wxyz)
    elif c.kind == "sphere":
        gprim = UsdGeom.Sphere.Define(stage, path)
        gprim.CreateRadiusAttr(c.radius)
        _set_pose(gprim.GetPrim(), c.pos, c.quat_wxyz)
    else:
        raise ValueError(f"collision primitive at {path}: unknown kind {c.kind!r}")
    UsdPhysics.CollisionAPI.Apply(gprim.GetPrim())
    return gprim.GetPrim()


def _material(stage: Usd.Stage, path: str, friction: float) -> UsdShade.Material:
    material = UsdShade.Material.Define(stage, path)
    api = UsdPhysics.MaterialAPI.Apply(material.GetPrim())
    api.CreateStaticFrictionAttr(friction)
    api.CreateDynamicFrictionAttr(friction)
    api.CreateRestitutionAttr(0.0)
    return material


def _bind(prim: Usd.Prim, material: UsdShade.Material) -> None:
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(
        material, UsdShade.Tokens.weakerThanDescendants, "physics"
    )


def _body(stage: Usd.Stage, root: str, body: Body, material: UsdShade.Material) -> Usd.Prim:
    prim = UsdGeom.Xform.Define(stage, f"{root}/{body.name}").GetPrim()
    _set_pose(prim, body.pos, body.quat_wxyz)
    UsdPhysics.RigidBodyAPI.Apply(prim)
    mass = UsdPhysics.MassAPI.Apply(prim)
    mass.CreateMassAttr(body.mass)
    mass.CreateCenterOfMassAttr(Gf.Vec3f(*body.com))
    moments, axes = principal_inertia(body.inertia)
    mass.CreateDiagonalInertiaAttr(Gf.Vec3f(*moments.tolist()))
    mass.CreatePrincipalAxesAttr(_quatf(axes))
    prim.AddAppliedSchema("NewtonMassAPI")
    prim.CreateAttribute("newton:inertia", Sdf.ValueTypeNames.DoubleArray).Set(list(body.inertia))
    for i, c in enumerate(body.collisions):
        # A named collider keeps its name: the scene finds a leg's foot by it.
        name = c.name or f"{c.kind}_{i:02d}"
        _bind(_collider(stage, Sdf.Path(f"{root}/{body.name}/collisions/{name}"), c), material)
    return prim


def author_robot_stage(robot: Robot) -> Usd.Stage:
    """The robot's articulation, in memory."""
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    root = f"/{robot.name}"
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, root).GetPrim())
    material = _material(stage, f"{root}/materials/contact", robot.ground_friction)
    for body in robot.bodies:
        prim = _body(stage, root, body, material)
        if body is robot.base:
            UsdPhysics.ArticulationRootAPI.Apply(prim)
            prim.AddAppliedSchema("NewtonArticulationRootAPI")
            prim.CreateAttribute("newton:selfCollisionEnabled", Sdf.ValueTypeNames.Bool).Set(False)
    UsdGeom.Scope.Define(stage, f"{root}/joints")
    for j in robot.joints:
        joint = UsdPhysics.RevoluteJoint.Define(stage, f"{root}/joints/{j.name}")
        joint.CreateBody0Rel().SetTargets([Sdf.Path(f"{root}/{j.parent}")])
        joint.CreateBody1Rel().SetTargets([Sdf.Path(f"{root}/{j.child}")])
        joint.CreateLocalPos0Attr(Gf.Vec3f(*j.pos0))
        joint.CreateLocalRot0Attr(_quatf(j.rot0_wxyz))
        joint.CreateLocalPos1Attr(Gf.Vec3f(0.0, 0.0, 0.0))
        joint.CreateLocalRot1Attr(_quatf(j.rot1_wxyz))
        joint.CreateAxisAttr(UsdPhysics.Tokens.x)
        # UsdPhysics angular limits are in degrees.
        joint.CreateLowerLimitAttr(math.degrees(j.lower))
        joint.CreateUpperLimitAttr(math.degrees(j.upper))
        prim = joint.GetPrim()
        prim.AddAppliedSchema("NewtonJointAPI")
        prim.CreateAttribute("newton:velocityLimit", Sdf.ValueTypeNames.Float).Set(
            math.degrees(robot.drive(j.name).velocity_limit))
    return stage


def author_scene_layer(robot: Robot, robot_file: str) -> Sdf.Layer:
    """The scene (physics settings, ground, the robot referenced from ``robot_file``), in memory."""
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdPhysics.SetStageKilogramsPerUnit(stage, 1.0)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/World").GetPrim())
    scene = UsdPhysics.Scene.Define(stage, "/World/physicsScene")
    scene.CreateGravityDirectionAttr(Gf.Vec3f(0.0, 0.0, -1.0))
    scene.CreateGravityMagnitudeAttr(GRAVITY)
    scene.GetPrim().AddAppliedSchema("NewtonSceneAPI")
    scene.GetPrim().CreateAttribute("newton:timeStepsPerSecond", Sdf.ValueTypeNames.Int).Set(PHYSICS_HZ)
    ground = UsdGeom.Plane.Define(stage, "/World/ground")
    ground.CreateAxisAttr(UsdGeom.Tokens.z)
    UsdPhysics.CollisionAPI.Apply(ground.GetPrim())
    _bind(ground.GetPrim(), _material(stage, "/World/materials/ground", robot.ground_friction))
    ref = UsdGeom.Xform.Define(stage, f"/World/{robot.name}").GetPrim()
    UsdGeom.Xformable(ref).AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(0.0, 0.0, robot.spawn_height))
    # The reference is added on a stage-less copy of the layer: an in-memory stage cannot resolve the
    # relative path and would warn while recomposing.
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.ImportFromString(stage.GetRootLayer().ExportToString())
    layer.GetPrimAtPath(f"/World/{robot.name}").referenceList.Prepend(Sdf.Reference(f"./{robot_file}"))
    return layer


def robot_usd_texts(robot: Robot, robot_file: str) -> tuple[str, str]:
    """The text of ``<robot>.usda`` and of the scene that references it as ``robot_file``."""
    # Keep the stage referenced while exporting: its root layer dies with it.
    robot_stage = author_robot_stage(robot)
    return robot_stage.GetRootLayer().ExportToString(), author_scene_layer(robot, robot_file).ExportToString()


def author(robot: str = "anymal_c", out: str | None = None) -> list[Path]:
    """Write ``<robot>.usda`` and ``<robot>_scene.usda`` into ``out`` (default ``robots/``)."""
    description = get_robot(robot)
    out_dir = Path(out) if out is not None else USD_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    robot_path, scene_path = usd_files(robot, out_dir)
    for path, text in zip((robot_path, scene_path), robot_usd_texts(description, robot_path.name), strict=True):
        path.write_text(text)
    return [robot_path, scene_path]
