"""The robot's layout that the kernels and the scene index by, defined once.

``wp.constant`` returns its value, so each name below is at once a compile-time constant of the kernels
and a plain int of the host. Canonical joint order: LF, RF, LH, RH × HAA, HFE, KFE. Contact groups
(the columns of ``Scene.contact_force``): the base, then per leg in canonical leg order the hip, the
thigh, the shank without its foot sphere, and the foot sphere.
"""

import warp as wp

NUM_LEGS = wp.constant(4)
NUM_JOINTS = wp.constant(12)
JOINT_COORDS = wp.constant(7 + NUM_JOINTS)
"""Newton's ``joint_q`` columns of one world: the free joint's position (3) and quaternion (4), then the joints."""
JOINT_DOFS = wp.constant(6 + NUM_JOINTS)
"""Newton's ``joint_qd`` / ``joint_f`` columns of one world: the free joint's linear and angular parts, then the joints."""

BASE_GROUP = wp.constant(0)
HIP_GROUP0 = wp.constant(1)
THIGH_GROUP0 = wp.constant(HIP_GROUP0 + NUM_LEGS)
SHANK_GROUP0 = wp.constant(THIGH_GROUP0 + NUM_LEGS)
FOOT_GROUP0 = wp.constant(SHANK_GROUP0 + NUM_LEGS)
CONTACT_GROUPS = wp.constant(FOOT_GROUP0 + NUM_LEGS)
"""Every group before the feet is a body that should not touch the ground (``FOOT_GROUP0`` of them)."""

HIP_GROUPS = tuple(range(HIP_GROUP0, HIP_GROUP0 + NUM_LEGS))
THIGH_GROUPS = tuple(range(THIGH_GROUP0, THIGH_GROUP0 + NUM_LEGS))
SHANK_GROUPS = tuple(range(SHANK_GROUP0, SHANK_GROUP0 + NUM_LEGS))
FOOT_GROUPS = tuple(range(FOOT_GROUP0, FOOT_GROUP0 + NUM_LEGS))
