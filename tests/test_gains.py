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
    m = gains.measure(dataclasses.replace(base, control=dataclasses.replace(base.control, actuator="dc")), steps=6,
                      device="cpu")
    assert 0.3 < m["base height [m]"] < 0.7 and m["knee sag [rad]"] >= 0.0
    assert 0.0 <= m["share > 7.5 rad/s"] <= 1.0 and m["|q̇| p50 [rad/s]"] <= m["|q̇| p99 [rad/s]"]
    assert m["r_ext per step"] == pytest.approx(sum(m[f"{t} per step"] for t in TERMS), rel=1e-5, abs=1e-7)
    assert m["r_ext per step"] < 0.0  # random actions cost more than a few seconds of feet air time earn
    table = gains.table({"a": m, "b": m}).splitlines()
    assert table[0] == "| | a | b |" and len(table) == 2 + len(m)
    assert all(np.isfinite(v) for v in m.values())
