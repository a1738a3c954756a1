"""ANYmal-C data, the authored USD and what Newton loads from it, against the reference tables and URDF."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import warp as wp

import newton
from robots import ANYMAL_C, USD_DIR, get_robot, usd_files
from tools.usd_author import author, principal_inertia

TOTAL_MASS = 52.13485
# Table D's principal moments (USD diagonalInertia) [kg·m²], for a few bodies.
PRINCIPAL = {
    "base": (0.21451253, 1.78521527, 1.83584508),
    "LF_HIP": (0.00329081, 0.00491868, 0.00585729),
    "RF_THIGH": (0.00418451, 0.02989329, 0.03025113),
    "LH_SHANK": (0.00111927, 0.00923838, 0.01016366),
}
FEET_NOMINAL = {
    "LF": (0.45267, 0.30116, -0.51882),
    "RF": (0.45267, -0.30116, -0.51882),
    "LH": (-0.45267, 0.30116, -0.51882),
    "RH": (-0.45267, -0.30116, -0.51882),
}


def tensor(inertia) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def quat_matrix_wxyz(q) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def transform_matrix(tf) -> np.ndarray:
    """Newton transform (px, py, pz, qx, qy, qz, qw) → 4×4."""
    m = np.eye(4)
    m[:3, :3] = quat_matrix_wxyz((tf[6], tf[3], tf[4], tf[5]))
    m[:3, 3] = tf[:3]
    return m


def load_usd_model(path: Path) -> tuple[newton.Model, dict[str, int], dict[str, int]]:
    b = newton.ModelBuilder()
    b.default_shape_cfg.density = 0.0
    b.add_usd(str(path), enable_self_collisions=False)
    model = b.finalize(device="cpu")
    bodies = {label.rsplit("/", 1)[-1]: i for i, label in enumerate(model.body_label)}
    joints = {label.rsplit("/", 1)[-1]: i for i, label in enumerate(model.joint_label)}
    return model, bodies, joints


@pytest.fixture(scope="module")
def usd_model(repo_root):
    return load_usd_model(repo_root / "robots" / "anymal_c.usda")


def fk(model: newton.Model, joints: dict[str, int], q_by_name: dict[str, float]) -> np.ndarray:
    """Body transforms (body_count, 7) with the base at the origin and the given joint angles."""
    q = np.zeros(model.joint_coord_count, dtype=np.float32)
    q[6] = 1.0
    q_start = model.joint_q_start.numpy()
    for name, value in q_by_name.items():
        q[q_start[joints[name]]] = value
    state = model.state()
    newton.eval_fk(model, wp.array(q, device="cpu"), model.joint_qd, state)
    return state.body_q.numpy()


def test_data_totals_and_registry():
    assert sum(b.mass for b in ANYMAL_C.bodies) == pytest.approx(TOTAL_MASS, abs=1e-6)
    assert len(ANYMAL_C.bodies) == 13 and len(ANYMAL_C.joints) == 12
    assert ANYMAL_C.joint_order[:3] == ("LF_HAA", "LF_HFE", "LF_KFE") and ANYMAL_C.joint_order[3] == "RF_HAA"
    assert get_robot("anymal_c") is ANYMAL_C
    with pytest.raises(ValueError, match="unknown robot 'spot'"):
        get_robot("spot")


def test_principal_axes_reproduce_tensor():
    for body in ANYMAL_C.bodies:
        moments, q = principal_inertia(body.inertia)
        r = quat_matrix_wxyz(q)
        np.testing.assert_allclose(r @ np.diag(moments) @ r.T, tensor(body.inertia), atol=1e-12)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12 and q[0] >= 0
        if body.name in PRINCIPAL:
            np.testing.assert_allclose(moments, PRINCIPAL[body.name], atol=1e-8)


def test_regenerated_usd_is_identical(tmp_path, repo_root):
    written = author("anymal_c", str(tmp_path))
    assert written == list(usd_files("anymal_c", tmp_path))
    assert USD_DIR == repo_root / "robots"
    for p in written:
        assert p.read_text() == (USD_DIR / p.name).read_text(), f"{p.name} differs from the committed file"
    with pytest.raises(ValueError, match="unknown robot"):
        author("nope", str(tmp_path))


def test_loaded_mass_properties(usd_model):
    model, bodies, _ = usd_model
    mass = model.body_mass.numpy()
    com = model.body_com.numpy()
    inertia = model.body_inertia.numpy()
    assert float(mass.sum()) == pytest.approx(TOTAL_MASS, abs=1e-4)
    assert sorted(bodies) == sorted(b.name for b in ANYMAL_C.bodies)
    for body in ANYMAL_C.bodies:
        i = bodies[body.name]
        assert mass[i] == pytest.approx(body.mass, rel=1e-6), body.name
        np.testing.assert_allclose(com[i], body.com, atol=1e-6, err_msg=body.name)
        np.testing.assert_allclose(inertia[i], tensor(body.inertia), rtol=1e-5, atol=1e-9, err_msg=body.name)


def test_feet_at_nominal_stance(usd_model):
    model, bodies, joints = usd_model
    body_q = fk(model, joints, dict(zip(ANYMAL_C.joint_order, ANYMAL_C.nominal_q, strict=True)))
    by_name = {b.name: b for b in ANYMAL_C.bodies}
    for leg in ANYMAL_C.legs:
        # The foot is the shank's collider of the leg's foot name, a sphere, in the shank's frame.
        (foot,) = (c for c in by_name[leg.shank].collisions if c.name == leg.foot)
        assert foot.kind == "sphere"
        centre = transform_matrix(body_q[bodies[leg.shank]]) @ np.array([*foot.pos, 1.0])
        np.testing.assert_allclose(centre[:3], FEET_NOMINAL[leg.name], atol=1e-4, err_msg=leg.name)


def test_fk_matches_urdf_import(usd_model, shared_dir):
    urdf = shared_dir / "anymal_c" / "anymal.urdf"
    if not urdf.is_file():
        pytest.skip(f"reference URDF not found at {urdf} (set CSD_TEST_SHARED)")
    model, bodies, joints = usd_model
    b = newton.ModelBuilder()
    b.default_shape_cfg.density = 0.0
    b.add_urdf(str(urdf), floating=True, collapse_fixed_joints=True, enable_self_collisions=False)
    ref = b.finalize(device="cpu")
    ref_bodies = {label.rsplit("/", 1)[-1]: i for i, label in enumerate(ref.body_label)}
    ref_joints = {label.rsplit("/", 1)[-1]: i for i, label in enumerate(ref.joint_label)}
    assert set(ref_bodies) == set(bodies)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = {}
        for name in ANYMAL_C.joint_order:
            j = ANYMAL_C.joint(name)
            lo, hi = max(j.lower, -math.pi), min(j.upper, math.pi)
            q[name] = float(rng.uniform(lo, hi))
        ours, theirs = fk(model, joints, q), fk(ref, ref_joints, q)
        for name in bodies:
            np.testing.assert_allclose(
                transform_matrix(ours[bodies[name]]), transform_matrix(theirs[ref_bodies[name]]), atol=2e-6, err_msg=name
            )
