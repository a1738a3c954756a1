"""ANYbotics ANYmal C as data: the 13-body model with every fixed URDF joint merged.

Derived from ``anymal_c_simple_description`` v1.0.13 (ANYbotics AG, BSD 3-Clause; the licence is
``robots/LICENSE.anymal_c``), commit 87b68511622f0f17e78d9ddca7d862f150a93fb4, ``urdf/anymal.urdf``.
Each moving body merges its fixed children exactly (parallel-axis theorem about the merged COM), so
the totals equal the URDF's: 52.13485 kg.

Conventions: SI units (m, kg, rad). Quaternions are (w, x, y, z), USD's ``Gf.Quat`` order. A body
frame is the URDF child link of its revolute joint; inertia is about the body COM in the body frame.
Joint frames are USD ``localPos0``/``localRot0`` on the parent and ``localRot1`` on the child with
``localPos1 = 0``; every joint turns about +X of its frame. Where the URDF axis is -X the frames are
flipped 180 deg about Y on both sides (``axis_sign = -1``), which keeps the URDF's sign convention,
limits and nominal angles.
"""

from __future__ import annotations

from robots.spec import Body, Collision, Drive, Joint, Leg, Robot, Source

ANYDRIVE_3 = dict(saturation_effort=120.0, effort_limit=80.0, velocity_limit=7.5)
"""Isaac Lab's ANYdrive 3 (``ANYDRIVE_3_SIMPLE_ACTUATOR_CFG``, the same limits as its LSTM actuator net's)."""


BODIES: tuple[Body, ...] = (
    Body(
        name='base',
        mass=26.37317,
        com=(-0.017793943144, -0.000178169613, 0.008504339016),
        inertia=(0.216711743308, 1.78516168862, 1.83369944958, 0.00922381130735, 0.0589331887048, -0.000163778017293),
        pos=(0.0, 0.0, 0.0),
        quat_wxyz=(1.0, 0.0, 0.0, 0.0),
        collisions=(
            Collision('box', 'base', pos=(0.0, 0.0, 0.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0), size=(0.58, 0.14, 0.18)),
            Collision('cylinder', 'base', pos=(0.2175, 0.07, 0.0), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.09, length=0.145),
            Collision('cylinder', 'base', pos=(-0.2175, 0.07, 0.0), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.09, length=0.145),
            Collision('cylinder', 'base', pos=(0.2175, -0.07, 0.0), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.09, length=0.145),
            Collision('cylinder', 'base', pos=(-0.2175, -0.07, 0.0), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.09, length=0.145),
            Collision('box', 'face_front', pos=(0.4695, 0.0, 0.0), quat_wxyz=(1.0, 0.0, 0.0, 0.0), size=(0.11, 0.14, 0.18)),
            Collision('cylinder', 'face_front', pos=(0.4695, 0.07, 0.0), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.09, length=0.11),
            Collision('cylinder', 'face_front', pos=(0.4695, -0.07, 0.0), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.09, length=0.11),
            Collision('box', 'face_rear', pos=(-0.4695, 0.0, 0.0), quat_wxyz=(0.0, 0.0, 0.0, 1.0), size=(0.11, 0.14, 0.18)),
            Collision('cylinder', 'face_rear', pos=(-0.4695, -0.07, 0.0), quat_wxyz=(0.0, 0.7071067812, 0.0, -0.7071067812), radius=0.09, length=0.11),
            Collision('cylinder', 'face_rear', pos=(-0.4695, 0.07, 0.0), quat_wxyz=(0.0, 0.7071067812, 0.0, -0.7071067812), radius=0.09, length=0.11),
            Collision('box', 'imu_link', pos=(0.2488, 0.00835, 0.05128), quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812), size=(0.024, 0.024, 0.01)),
            Collision('cylinder', 'lidar_cage', pos=(-0.364, 0.0, 0.1335), quat_wxyz=(1.0, 0.0, 0.0, 0.0), radius=0.07, length=0.12),
        ),
    ),
    Body(
        name='LF_HIP',
        mass=2.781,
        com=(0.056660625674, -0.015293968803, -0.008297843165),
        inertia=(0.00329552642971, 0.00504434928769, 0.00572690385104, -1.03882330587e-05, 0.000107062232734, -0.000319491810723),
        pos=(0.2999, 0.104, 0.0),
        quat_wxyz=(0.2588190451, 0.9659258263, 0.0, 0.0),
        collisions=(
            Collision('cylinder', 'LF_HFE', pos=(0.0599, -0.0119598108, -0.006905), quat_wxyz=(0.3535533906, 0.6123724357, -0.6123724357, 0.3535533906), radius=0.05, length=0.14),
        ),
    ),
    Body(
        name='LF_THIGH',
        mass=3.071,
        com=(0.030814718333, 4.6499512e-05, -0.245695734289),
        inertia=(0.029563793514, 0.0299040493329, 0.0048610845306, 4.42919017759e-05, 0.00414242595281, 9.44799611879e-05),
        pos=(0.3598, 0.18781, 0.0),
        quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812),
        collisions=(
            Collision('cylinder', 'LF_thigh_fixed', pos=(0.04, 0.0, 0.0), quat_wxyz=(0.5, 0.5, -0.5, -0.5), radius=0.065, length=0.08),
            Collision('box', 'LF_thigh_fixed', pos=(0.03, 0.0, -0.1413135), quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812), size=(0.075, 0.06, 0.282627)),
            Collision('cylinder', 'LF_KFE', pos=(0.0303, 0.0, -0.285), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.05, length=0.14),
        ),
    ),
    Body(
        name='LF_SHANK',
        mass=0.58842,
        com=(0.005461999253, -0.06125276945, -0.080659781109),
        inertia=(0.0101611414364, 0.00881037982134, 0.00154978408097, -5.35713292194e-05, -2.26604268296e-05, -0.00181935369481),
        pos=(0.3598, 0.28811, -0.285),
        quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812),
        collisions=(
            Collision('cylinder', 'LF_shank_fixed', pos=(0.02, 0.0, 0.0), quat_wxyz=(0.5, 0.5, -0.5, -0.5), radius=0.06, length=0.04),
            Collision('box', 'LF_shank_fixed', pos=(0.02, -0.057499, 0.0), quat_wxyz=(0.5, 0.5, -0.5, -0.5), size=(0.114998, 0.0675, 0.04)),
            Collision('cylinder', 'LF_FOOT', pos=(0.01305, -0.08795, -0.168985), quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812), radius=0.0175, length=0.282504),
            Collision('sphere', 'LF_FOOT', pos=(0.01305, -0.08795, -0.31547), quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812), radius=0.03, name='foot'),
        ),
    ),
    Body(
        name='RF_HIP',
        mass=2.781,
        com=(0.056763322546, 0.015293968803, -0.008297843165),
        inertia=(0.00329552642971, 0.00504617028808, 0.00572872485143, -1.1005261352e-05, -0.000109121102842, 0.000319491810724),
        pos=(0.2999, -0.104, 0.0),
        quat_wxyz=(0.2588190451, -0.9659258263, 0.0, 0.0),
        collisions=(
            Collision('cylinder', 'RF_HFE', pos=(0.0599, 0.0119598108, -0.006905), quat_wxyz=(0.3535533906, -0.6123724357, -0.6123724357, -0.3535533906), radius=0.05, length=0.14),
        ),
    ),
    Body(
        name='RF_THIGH',
        mass=3.071,
        com=(0.030814718333, 4.6499511e-05, -0.245695734289),
        inertia=(0.029563793514, 0.0299040493329, 0.0048610845306, 4.439590178e-05, 0.00414242595281, 0.000114793961099),
        pos=(0.3598, -0.18781, 0.0),
        quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812),
        collisions=(
            Collision('cylinder', 'RF_thigh_fixed', pos=(0.04, 0.0, 0.0), quat_wxyz=(0.5, 0.5, 0.5, 0.5), radius=0.065, length=0.08),
            Collision('box', 'RF_thigh_fixed', pos=(0.03, 0.0, -0.1413135), quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812), size=(0.075, 0.06, 0.282627)),
            Collision('cylinder', 'RF_KFE', pos=(0.0303, 0.0, -0.285), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.05, length=0.14),
        ),
    ),
    Body(
        name='RF_SHANK',
        mass=0.58842,
        com=(0.005461999253, 0.06125276945, -0.080659781109),
        inertia=(0.0101611414364, 0.00881037982134, 0.00154978408097, 5.35713292194e-05, -2.26604268296e-05, 0.00181935369481),
        pos=(0.3598, -0.28811, -0.285),
        quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812),
        collisions=(
            Collision('cylinder', 'RF_shank_fixed', pos=(0.02, 0.0, 0.0), quat_wxyz=(0.5, 0.5, 0.5, 0.5), radius=0.06, length=0.04),
            Collision('box', 'RF_shank_fixed', pos=(0.02, 0.057499, 0.0), quat_wxyz=(0.5, 0.5, 0.5, 0.5), size=(0.114998, 0.0675, 0.04)),
            Collision('cylinder', 'RF_FOOT', pos=(0.01305, 0.08795, -0.168985), quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812), radius=0.0175, length=0.282504),
            Collision('sphere', 'RF_FOOT', pos=(0.01305, 0.08795, -0.31547), quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812), radius=0.03, name='foot'),
        ),
    ),
    Body(
        name='LH_HIP',
        mass=2.781,
        com=(0.056763322546, 0.015293968803, -0.008297843165),
        inertia=(0.00329552642971, 0.00504617028808, 0.00572872485143, -1.10052613479e-05, -0.000109121102842, 0.000319491810723),
        pos=(-0.2999, 0.104, 0.0),
        quat_wxyz=(0.0, 0.0, 0.9659258263, -0.2588190451),
        collisions=(
            Collision('cylinder', 'LH_HFE', pos=(0.0599, 0.0119598108, -0.006905), quat_wxyz=(0.3535533906, -0.6123724357, -0.6123724357, -0.3535533906), radius=0.05, length=0.14),
        ),
    ),
    Body(
        name='LH_THIGH',
        mass=3.071,
        com=(0.030814718333, 4.6499512e-05, -0.245695734289),
        inertia=(0.029563793514, 0.0299040493329, 0.0048610845306, 4.43959017759e-05, 0.00414242595281, 0.000114793961188),
        pos=(-0.3598, 0.18781, 0.0),
        quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812),
        collisions=(
            Collision('cylinder', 'LH_thigh_fixed', pos=(0.04, 0.0, 0.0), quat_wxyz=(0.5, 0.5, -0.5, -0.5), radius=0.065, length=0.08),
            Collision('box', 'LH_thigh_fixed', pos=(0.03, 0.0, -0.1413135), quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812), size=(0.075, 0.06, 0.282627)),
            Collision('cylinder', 'LH_KFE', pos=(0.0303, 0.0, -0.285), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.05, length=0.14),
        ),
    ),
    Body(
        name='LH_SHANK',
        mass=0.58842,
        com=(0.005461999252, 0.06125276945, -0.080659781109),
        inertia=(0.0101611414364, 0.00881037982134, 0.00154978408097, 5.35713292326e-05, -2.26604268474e-05, 0.00181935369481),
        pos=(-0.3598, 0.28811, -0.285),
        quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812),
        collisions=(
            Collision('cylinder', 'LH_shank_fixed', pos=(0.02, 0.0, 0.0), quat_wxyz=(0.5, 0.5, -0.5, -0.5), radius=0.06, length=0.04),
            Collision('box', 'LH_shank_fixed', pos=(0.02, 0.057499, 0.0), quat_wxyz=(0.5, 0.5, -0.5, -0.5), size=(0.114998, 0.0675, 0.04)),
            Collision('cylinder', 'LH_FOOT', pos=(0.01305, 0.08795, -0.168985), quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812), radius=0.0175, length=0.282504),
            Collision('sphere', 'LH_FOOT', pos=(0.01305, 0.08795, -0.31547), quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812), radius=0.03, name='foot'),
        ),
    ),
    Body(
        name='RH_HIP',
        mass=2.781,
        com=(0.056660625674, -0.015293968803, -0.008297843165),
        inertia=(0.00329552642971, 0.0050443492877, 0.00572690385105, -1.0388233062e-05, 0.000107062232734, -0.000319491810724),
        pos=(-0.2999, -0.104, 0.0),
        quat_wxyz=(0.0, 0.0, 0.9659258263, 0.2588190451),
        collisions=(
            Collision('cylinder', 'RH_HFE', pos=(0.0599, -0.0119598108, -0.006905), quat_wxyz=(0.3535533906, 0.6123724357, -0.6123724357, 0.3535533906), radius=0.05, length=0.14),
        ),
    ),
    Body(
        name='RH_THIGH',
        mass=3.071,
        com=(0.030814718333, 4.6499511e-05, -0.245695734289),
        inertia=(0.029563793514, 0.0299040493329, 0.0048610845306, 4.429190178e-05, 0.00414242595281, 9.44799610993e-05),
        pos=(-0.3598, -0.18781, 0.0),
        quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812),
        collisions=(
            Collision('cylinder', 'RH_thigh_fixed', pos=(0.04, 0.0, 0.0), quat_wxyz=(0.5, 0.5, 0.5, 0.5), radius=0.065, length=0.08),
            Collision('box', 'RH_thigh_fixed', pos=(0.03, 0.0, -0.1413135), quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812), size=(0.075, 0.06, 0.282627)),
            Collision('cylinder', 'RH_KFE', pos=(0.0303, 0.0, -0.285), quat_wxyz=(0.7071067812, 0.0, 0.7071067812, 0.0), radius=0.05, length=0.14),
        ),
    ),
    Body(
        name='RH_SHANK',
        mass=0.58842,
        com=(0.005461999252, -0.06125276945, -0.080659781109),
        inertia=(0.0101611414364, 0.00881037982134, 0.00154978408097, -5.35713292326e-05, -2.26604268474e-05, -0.00181935369481),
        pos=(-0.3598, -0.28811, -0.285),
        quat_wxyz=(0.7071067812, 0.0, 0.0, -0.7071067812),
        collisions=(
            Collision('cylinder', 'RH_shank_fixed', pos=(0.02, 0.0, 0.0), quat_wxyz=(0.5, 0.5, 0.5, 0.5), radius=0.06, length=0.04),
            Collision('box', 'RH_shank_fixed', pos=(0.02, -0.057499, 0.0), quat_wxyz=(0.5, 0.5, 0.5, 0.5), size=(0.114998, 0.0675, 0.04)),
            Collision('cylinder', 'RH_FOOT', pos=(0.01305, -0.08795, -0.168985), quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812), radius=0.0175, length=0.282504),
            Collision('sphere', 'RH_FOOT', pos=(0.01305, -0.08795, -0.31547), quat_wxyz=(0.7071067812, 0.0, 0.0, 0.7071067812), radius=0.03, name='foot'),
        ),
    ),
)

JOINTS: tuple[Joint, ...] = (
    Joint('LF_HAA', 'base', 'LF_HIP', pos0=(0.2999, 0.104, 0.0),
          rot0_wxyz=(0.2588190451, 0.9659258263, 0.0, 0.0), rot1_wxyz=(1.0, 0.0, 0.0, 0.0),
          axis_sign=1, lower=-0.72, upper=0.49),
    Joint('LF_HFE', 'LF_HIP', 'LF_THIGH', pos0=(0.0599, -0.0725815891, -0.041905),
          rot0_wxyz=(0.1830127019, -0.6830127019, 0.6830127019, 0.1830127019), rot1_wxyz=(1.0, 0.0, 0.0, 0.0),
          axis_sign=1, lower=-9.42477796077, upper=9.42477796077),
    Joint('LF_KFE', 'LF_THIGH', 'LF_SHANK', pos0=(0.1003, 0.0, -0.285),
          rot0_wxyz=(1.0, 0.0, 0.0, 0.0), rot1_wxyz=(1.0, 0.0, 0.0, 0.0),
          axis_sign=1, lower=-9.42477796077, upper=9.42477796077),
    Joint('RF_HAA', 'base', 'RF_HIP', pos0=(0.2999, -0.104, 0.0),
          rot0_wxyz=(0.2588190451, -0.9659258263, 0.0, 0.0), rot1_wxyz=(1.0, 0.0, 0.0, 0.0),
          axis_sign=1, lower=-0.49, upper=0.72),
    Joint('RF_HFE', 'RF_HIP', 'RF_THIGH', pos0=(0.0599, 0.0725815891, -0.041905),
          rot0_wxyz=(0.6830127019, -0.1830127019, -0.1830127019, -0.6830127019), rot1_wxyz=(0.0, 0.0, 1.0, 0.0),
          axis_sign=-1, lower=-9.42477796077, upper=9.42477796077),
    Joint('RF_KFE', 'RF_THIGH', 'RF_SHANK', pos0=(0.1003, 0.0, -0.285),
          rot0_wxyz=(0.0, 0.0, 1.0, 0.0), rot1_wxyz=(0.0, 0.0, 1.0, 0.0),
          axis_sign=-1, lower=-9.42477796077, upper=9.42477796077),
    Joint('LH_HAA', 'base', 'LH_HIP', pos0=(-0.2999, 0.104, 0.0),
          rot0_wxyz=(0.9659258263, -0.2588190451, 0.0, 0.0), rot1_wxyz=(0.0, 0.0, 1.0, 0.0),
          axis_sign=-1, lower=-0.72, upper=0.49),
    Joint('LH_HFE', 'LH_HIP', 'LH_THIGH', pos0=(0.0599, 0.0725815891, -0.041905),
          rot0_wxyz=(0.1830127019, 0.6830127019, 0.6830127019, -0.1830127019), rot1_wxyz=(1.0, 0.0, 0.0, 0.0),
          axis_sign=1, lower=-9.42477796077, upper=9.42477796077),
    Joint('LH_KFE', 'LH_THIGH', 'LH_SHANK', pos0=(0.1003, 0.0, -0.285),
          rot0_wxyz=(1.0, 0.0, 0.0, 0.0), rot1_wxyz=(1.0, 0.0, 0.0, 0.0),
          axis_sign=1, lower=-9.42477796077, upper=9.42477796077),
    Joint('RH_HAA', 'base', 'RH_HIP', pos0=(-0.2999, -0.104, 0.0),
          rot0_wxyz=(0.9659258263, 0.2588190451, 0.0, 0.0), rot1_wxyz=(0.0, 0.0, 1.0, 0.0),
          axis_sign=-1, lower=-0.49, upper=0.72),
    Joint('RH_HFE', 'RH_HIP', 'RH_THIGH', pos0=(0.0599, -0.0725815891, -0.041905),
          rot0_wxyz=(0.6830127019, 0.1830127019, -0.1830127019, 0.6830127019), rot1_wxyz=(0.0, 0.0, 1.0, 0.0),
          axis_sign=-1, lower=-9.42477796077, upper=9.42477796077),
    Joint('RH_KFE', 'RH_THIGH', 'RH_SHANK', pos0=(0.1003, 0.0, -0.285),
          rot0_wxyz=(0.0, 0.0, 1.0, 0.0), rot1_wxyz=(0.0, 0.0, 1.0, 0.0),
          axis_sign=-1, lower=-9.42477796077, upper=9.42477796077),
)


LEG_NAMES = ("LF", "RF", "LH", "RH")

ANYMAL_C = Robot(
    name="anymal_c",
    bodies=BODIES,
    joints=JOINTS,
    legs=tuple(Leg(leg, f"{leg}_HIP", f"{leg}_THIGH", f"{leg}_SHANK", (f"{leg}_HAA", f"{leg}_HFE", f"{leg}_KFE"), "foot")
               for leg in LEG_NAMES),
    # kp 150, kd 5 and armature 0.06 as Newton's ANYmal-C walking example (docs/TRAINING.md says why not the
    # framework DC actuator's kp 40).
    drives=(Drive(**ANYDRIVE_3, kp=150.0, kd=5.0, armature=0.06),) * 12,
    # Newton's ANYmal-C example and Isaac Lab's ANYMAL_C_CFG use this stance; feet at z = -0.51882 m.
    nominal_q=(0.0, 0.4, -0.8, 0.0, 0.4, -0.8, 0.0, -0.4, 0.8, 0.0, -0.4, 0.8),
    # The lowest point of the foot spheres in that stance is 0.54882 m below the base origin.
    touchdown_height=0.54882,
    # Isaac Lab's ANYMAL_C_CFG spawn height, which the base_height term also pulls towards.
    spawn_height=0.6,
    base_height_target=0.6,
    action_scale=0.5,
    # Isaac Lab's (Orbit's) default ground material, the paper's simulator.
    ground_friction=1.0,
    source=Source("anymal_c_simple_description/urdf/anymal.urdf", "87b68511622f0f17e78d9ddca7d862f150a93fb4",
                  "BSD-3-Clause, Copyright 2020 ANYbotics AG (robots/LICENSE.anymal_c)"),
)

ROBOT = ANYMAL_C
