"""`csd profile` on the CPU: every stage reported, non-negative, adding up to the total; training stages too."""

from __future__ import annotations

import json

import numpy as np
import pytest

from csd import config as C
from train.cli import main

STAGES = {"actions", "pd", "solver", "contacts", "state", "rewards", "terminations", "log", "reset", "obs"}
TRAIN_STAGES = STAGES | {"act", "check_finite", "encoder_reward", "storage", "episode_stats", "returns", "ppo_update",
                         "encoder_update", "update_other"}


def test_the_performance_guide_names_every_stage_the_profile_reports(repo_root):
    text = (repo_root / "docs" / "PERFORMANCE.md").read_text()
    assert not {stage for stage in TRAIN_STAGES | {"physics"} if f"`{stage}`" not in text}


def test_profile_json_on_cpu(tmp_path, capsys):
    """The env's profile and, with a run's --config, training's with its method, from one run."""
    cfg = C.TrainConfig(
        objective=C.ObjectiveConfig(method="lsd", encoder_epochs=2, encoder_mini_batches=2),
        ppo=C.PPOConfig(actor_hidden=(16,), critic_hidden=(16,), num_steps_per_env=3, num_learning_epochs=2,
                        num_mini_batches=2),
    )
    config = tmp_path / "config.json"
    config.write_text(json.dumps(C.to_dict(cfg)))
    out = tmp_path / "reports" / "profile.json"  # a folder that does not exist yet
    argv = ["--device", "cpu", "--num-envs", "2", "--steps", "3", "--config", str(config), "--iterations", "1",
            "--format", "json", "--out", str(out)]
    assert main(["profile", *argv]) == 0
    report = json.loads(out.read_text())
    assert json.loads(capsys.readouterr().out) == report
    (p,) = report
    assert p["num_envs"] == 2
    assert set(p["stages"]) == STAGES
    assert all(s["ms_per_step"] >= 0 and s["us_per_step_per_world"] >= 0 for s in p["stages"].values())
    # The stages, each timed on its own, add up to the step timed whole (within the clock's own overhead).
    total = sum(s["ms_per_step"] for s in p["stages"].values())
    assert abs(total - p["total_ms_per_step"]) <= 0.1 * p["total_ms_per_step"]
    assert p["raw_env_steps_per_s"] > 0 and p["env_steps_per_s"] > 0
    assert 1 <= p["solver_iterations"] <= C.SceneConfig().solver_iterations
    t = p["train"]
    assert t["method"] == "lsd" and t["fast_update"] and t["steps_per_iteration"] == 3
    assert t["update_path"] == "fast"  # CUDA graphs are CUDA-only
    assert t["physics_over_raw"] is None  # physics is split into pd, solver and contacts off CUDA
    assert set(t["stages"]) == TRAIN_STAGES
    assert all(s["ms_per_iteration"] >= 0 for s in t["stages"].values())
    total = sum(s["ms_per_iteration"] for s in t["stages"].values())
    assert abs(total - t["total_ms_per_iteration"]) <= 0.1 * t["total_ms_per_iteration"]
    assert t["train_env_steps_per_s"] > 0
    assert 1 <= t["solver_iterations"] <= C.SceneConfig().solver_iterations
    # The runner's own phase clock, read over the same unsynchronised iterations: both phases ran, and
    # together they lie inside the iteration (its progress bar and episode means are outside them).
    assert t["collection_ms_per_iteration"] > 0 and t["learning_ms_per_iteration"] > 0
    assert t["collection_ms_per_iteration"] + t["learning_ms_per_iteration"] <= t["ms_per_iteration"]
    # One update under torch's profiler: its operators, heaviest first, the MLPs' matrix products among them.
    kernels = t["update_kernels"]
    assert 0 < len(kernels) <= 15
    ms = [k["ms_per_iteration"] for k in kernels]
    assert min(ms) >= 0 and ms == sorted(ms, reverse=True)
    assert min(k["calls_per_iteration"] for k in kernels) >= 1
    assert sum(ms) <= t["update_kernel_ms"] + 1e-9
    names = {k["name"] for k in kernels}
    assert names & {"aten::addmm", "aten::mm"}, names


def _hand_built_profiles() -> list:
    from tools.profile.report import Profile, TrainProfile

    rng = np.random.default_rng(3)
    out = []
    for n in (1024, 4096):
        raw, env, train = rng.uniform(1e5, 1e6, 3)
        stages = dict(zip(("actions", "pd", "solver"), rng.uniform(0.01, 2.0, 3)))
        out.append(Profile(
            num_envs=n, device="cuda:0", raw_steps_per_s=raw, env_steps_per_s=env, total_ms=sum(stages.values()),
            stages_ms=stages, kernels=[{"name": "eval_rigid_contacts", "ms_per_step": 0.5, "launches_per_step": 8.0}],
            peak_mem_bytes_per_world=float(rng.uniform(1e4, 1e5)), solver_iterations=float(rng.uniform(1, 10)),
            train=TrainProfile("ours", n == 4096, "fast, graphed" if n == 4096 else "stock", 24, 3, train, 300.0,
                               {"act": 12.0, "ppo_update": 250.0} | ({"physics": 96.0} if n == 4096 else {}), None,
                               float(rng.uniform(1, 10)), dict(zip(("collection", "learning"), rng.uniform(1, 100, 2))),
                               [{"name": "void cutlass::Kernel2<" + "x" * 200 + ">", "ms_per_iteration": 61.25,
                                 "calls_per_iteration": 120}, {"name": "elu", "ms_per_iteration": 7.5,
                                                                "calls_per_iteration": 360}], 90.0),
        ))
    return out


def _markdown_tables(text: str) -> dict[str, list[list[str]]]:
    tables, title = {}, None
    for line in text.splitlines():
        if line.startswith("**"):
            title = line.strip("*")
            tables[title] = []
        elif line.startswith("|") and not line.startswith("|:---"):
            tables[title].append([c.strip() for c in line.strip("|").split("|")])
    return tables


def test_the_report_derives_its_ratios_and_per_step_times_from_the_measurements():
    """A profile of chosen numbers, against the values worked out by hand."""
    from tools.profile.report import Profile, TrainProfile

    train = TrainProfile("ours", True, "fast", 24, 3, train_steps_per_s=2e4, total_ms_per_iteration=120.0,
                         stages_ms_per_iteration={"physics": 96.0, "act": 24.0}, peak_mem_bytes_per_world=None,
                         solver_iterations=3.0, phases_ms_per_iteration={"collection": 100.0, "learning": 20.0})
    d = Profile(num_envs=1024, device="cuda:0", raw_steps_per_s=1e5, env_steps_per_s=5e4, total_ms=4.0,
                stages_ms={"pd": 1.0, "solver": 3.0}, kernels=[], peak_mem_bytes_per_world=None, solver_iterations=2.0,
                train=train).to_dict()
    assert d["env_over_raw"] == pytest.approx(0.5)
    assert d["stages"]["solver"] == pytest.approx({"ms_per_step": 3.0, "us_per_step_per_world": 3e3 / 1024,
                                                   "share": 0.75})
    t = d["train"]
    assert t["train_over_raw"] == pytest.approx(0.2)
    assert t["ms_per_iteration"] == pytest.approx(1228.8)  # 1024 worlds × 24 steps at 20 000 steps/s
    assert t["total_ms_per_step"] == pytest.approx(5.0)
    assert t["stages"]["physics"] == pytest.approx({"ms_per_iteration": 96.0, "ms_per_step": 4.0,
                                                    "us_per_step_per_world": 4e3 / 1024, "share": 0.8})
    assert t["physics_over_raw"] == pytest.approx(4.0 / 10.24)  # raw: 1024 worlds at 1e5 steps/s, 10.24 ms


def test_markdown_report_carries_the_json_numbers():
    from tools.profile.report import format_table

    profiles = _hand_built_profiles()
    tables = _markdown_tables(format_table(profiles, markdown=True))
    head, *rows = next(t for k, t in tables.items() if k.startswith("scaling"))
    assert len(rows) == len(profiles) and all(len(r) == len(head) for r in rows)
    for p, r in zip(profiles, rows):
        cell = dict(zip(head, r))
        d = p.to_dict()
        assert int(cell["worlds"]) == p.num_envs
        assert float(cell["env/raw"]) == pytest.approx(d["env_over_raw"], abs=5e-4)
        assert float(cell["train steps/s"].replace(",", "")) == pytest.approx(d["train"]["train_env_steps_per_s"], abs=0.5)
        assert cell["update"] == ("fast, graphed" if p.train.fast_update else "stock")
        assert float(cell["solver its"]) == pytest.approx(p.solver_iterations, abs=5e-3)
        assert float(cell["train solver its"]) == pytest.approx(p.train.solver_iterations, abs=5e-3)
        assert float(cell["collect ms"]) == pytest.approx(p.train.phases_ms_per_iteration["collection"], abs=5e-3)
        assert float(cell["learn ms"]) == pytest.approx(p.train.phases_ms_per_iteration["learning"], abs=5e-3)
        if "physics" in p.train.stages_ms_per_iteration:  # 4 ms per step in training against raw stepping's
            assert float(cell["physics/raw"]) == pytest.approx(4.0 / (1e3 * p.num_envs / p.raw_steps_per_s), abs=5e-3)
        else:
            assert cell["physics/raw"] == "-"
        assert float(cell["env KiB/world"]) == pytest.approx(p.peak_mem_bytes_per_world / 1024, abs=0.05)
        assert cell["train KiB/world"] == "-"
        stage_head, *stage_rows = tables[f"stages at {p.num_envs} worlds (ungraphed, synchronised; total "
                                          f"{p.total_ms:.3f} ms/step)"]
        assert [r[0] for r in stage_rows] == list(p.stages_ms)
        shares = [float(r[stage_head.index("share")].rstrip("%")) for r in stage_rows]
        assert sum(shares) == pytest.approx(100.0, abs=0.2)
        kernel_head, *kernel_rows = tables[f"top kernels by device time of one update at {p.num_envs} worlds "
                                           "(torch's profiler; 90.00 ms over all of them)"]
        assert kernel_head == ["kernel", "ms/iter", "calls/iter"]
        long, short = (r[0] for r in kernel_rows)
        assert len(long) == 100 and long.startswith("void cutlass::Kernel2<x") and long.endswith("…")
        assert short == "elu"
        assert [(float(r[1]), int(r[2])) for r in kernel_rows] == [(61.25, 120), (7.5, 360)]


def test_text_report_aligns_every_table():
    from tools.profile.report import format_table

    for block in format_table(_hand_built_profiles()).split("\n\n"):
        _, *lines = block.splitlines()
        assert len({len(line) for line in lines}) == 1, block


def test_clocked_ungraphs_the_env_only_for_the_env_split():
    from types import SimpleNamespace

    from tools.profile.timing import StageClock, clocked

    clock = StageClock("cpu", 1)
    for graphed, inside in ((False, False), (True, True)):
        env = SimpleNamespace(stage_timer="timer", use_graph=True)
        with clocked(clock, env, graphed=graphed):
            assert env.stage_timer is clock and env.use_graph is inside
        assert env.stage_timer == "timer" and env.use_graph is True


def test_solver_iterations_are_the_maximum_over_worlds_per_probe():
    import warp as wp

    from tools.profile.timing import SolverIterations, StageClock

    rng = np.random.default_rng(5)
    draws = [rng.integers(1, 11, size=6).astype(np.int32) for _ in range(4)]
    scene = type("Scene", (), {})()
    seen = SolverIterations(scene)
    clock = StageClock("cpu", 1, probes={"solver": seen})
    for d in draws:
        scene.solver_iterations = wp.array(d, dtype=wp.int32, device="cpu")
        with clock("solver"):
            pass
        with clock("pd"):  # not probed
            scene.solver_iterations = wp.array(d + 100, dtype=wp.int32, device="cpu")
    assert seen.maxima == [int(d.max()) for d in draws]
    assert seen.mean == pytest.approx(np.mean([d.max() for d in draws]))


def test_profile_on_the_cpu_defaults_to_cpu_sized_world_counts(monkeypatch, capsys):
    import tools.profile as P

    seen = []
    monkeypatch.setattr(P, "run", lambda options, *a, **k: seen.append(tuple(options.num_envs)))
    assert main(["profile", "--device", "cpu"]) == 0
    assert f"CPU-sized defaults --num-envs {' '.join(map(str, P.NUM_ENVS['cpu']))}" in capsys.readouterr().err
    assert main(["profile", "--device", "cpu", "--num-envs", "2"]) == 0
    assert "CPU-sized" not in capsys.readouterr().err
    assert seen == [P.NUM_ENVS["cpu"], (2,)]
