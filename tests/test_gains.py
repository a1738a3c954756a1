"""tools/gains: the stance and random-action statistics it reports hold together."""

import dataclasses

import numpy as np
import pytest

from csd.config import EnvConfig
from kernels.rewards import TERMS
from tools import gains


@pytest.mark.slow
def test_measure_reports_a_standing_robot_and_terms_that_sum_to_r_ext():
    base = EnvConfig(num_envs=2)
    # 24 steps: the robot has dropped from its 0.6 m spawn onto its feet (the stance is read over the last 8).
    m = gains.measure(dataclasses.replace(base, control=dataclasses.replace(base.control, actuator="dc")), steps=24,
                      device="cpu")
    # kp 150 holds the stance near 0.51 m (docs/TRAINING.md); a robot still falling reads above, one whose knees
    # give way as kp 40's do (0.44 m, 0.53 rad of sag) below.
    assert 0.48 < m["base height [m]"] < 0.56 and 0.0 < m["knee sag [rad]"] < 0.2
    # Random actions push a few joints past the 7.5 rad/s limit (about 4 %, docs/TRAINING.md), which the DC drive's
    # torque–speed curve keeps from becoming most of them.
    assert 0.0 < m["share > 7.5 rad/s"] < 0.1 and m["|q̇| p50 [rad/s]"] < 7.5 < m["|q̇| p99 [rad/s]"]
    assert m["joint_vel_limits per step"] < 0.0
    assert m["r_ext per step"] == pytest.approx(sum(m[f"{t} per step"] for t in TERMS), rel=1e-5, abs=1e-7)
    assert m["r_ext per step"] < 0.0  # random actions cost more than a few seconds of feet air time earn
    table = gains.table({"a": m, "b": m}).splitlines()
    assert table[0] == "| | a | b |" and len(table) == 2 + len(m)
    assert all(np.isfinite(v) for v in m.values())
