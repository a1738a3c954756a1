"""``csd play``: the viewers, the page's controls as the policy sees them, recordings, and a real browser."""

from __future__ import annotations

import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch

from csd.config import PlayConfig
from train.cli import main

CHECKPOINT = str(Path(__file__).resolve().parent / "data" / "anymal_model_1.pt")
WORLDS = ["--num-envs", "2", "--device", "cpu"]


def _config(**kw) -> PlayConfig:
    return PlayConfig(checkpoint=CHECKPOINT, num_envs=2, device="cpu", port=0, **kw)


def test_bad_options_name_their_field():
    for kw, field in [({"viewer": "usd"}, "record"), ({"record": "play.usd"}, "record"),
                      ({"viewer": "null", "record": "play.viser"}, "record"), ({"magnitude": 1.5}, "magnitude"),
                      ({"goal": (1.0,)}, "goal"), ({"port": 70000}, "port"), ({"mode": "dance"}, "mode")]:
        with pytest.raises(ValueError, match=f"PlayConfig.{field}"):
            PlayConfig(**kw)


def test_the_null_viewer_runs_without_viser_and_sigterm_stops_it(monkeypatch, capsys):
    import train.play.session as session
    from train.play import Player

    monkeypatch.setitem(sys.modules, "viser", None)  # an install without the viewer extra
    monkeypatch.setattr(session, "SHIPPED_POLICY", Path("/nonexistent/anymal_c_ours_2d.pt"))
    step, taken = Player.step, []

    def step_then_terminate(self):
        taken.append(step(self))
        if len(taken) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return taken[-1]

    monkeypatch.setattr(Player, "step", step_then_terminate)
    assert main(["play", "--viewer", "null", *WORLDS]) == 128 + signal.SIGTERM
    assert len(taken) == 2 and all(math.isfinite(t.speed) and math.isfinite(t.intrinsic_reward) for t in taken)
    assert "playing an untrained policy" in capsys.readouterr().err


def test_without_viser_the_viewer_says_what_installs_it(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "viser", None)
    assert main(["play", *WORLDS]) == 2
    assert "pip install -e '.[viewer]'" in capsys.readouterr().err


def test_a_port_in_use_is_one_line_and_starts_nothing(capsys):
    pytest.importorskip("viser")
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        threads = threading.active_count()
        assert main(["play", "--port", str(port), "--checkpoint", CHECKPOINT, *WORLDS]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"csd: error: --port {port}: 127.0.0.1:{port} is in use; pass another --port (0: any free one)"
    assert threading.active_count() == threads


def test_only_loopback_addresses_keep_the_viewer_to_this_machine():
    from train.play.viewers import is_loopback

    assert all(is_loopback(h) for h in ("127.0.0.1", "127.0.1.1", "::1", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "::", "192.168.1.5", "example.org"))


@pytest.fixture(scope="module")
def session():
    """A served viser session of 2 worlds of the test checkpoint, its scene drawn once."""
    pytest.importorskip("viser")
    from train.play import Session

    s = Session(_config())
    s.frame(None)
    yield s
    s.close()


def _policy_skills(session) -> torch.Tensor:
    """The z in the observation the policy acts on next, after the page's controls are applied."""
    p = session.player
    p.controls = session.panel.controls()
    return p.apply_controls()["policy"][:, -p.run.skill_dim:].clone()


def test_the_server_answers_with_the_viewer_page(session):
    assert session.url.startswith("http://127.0.0.1:")
    with urllib.request.urlopen(session.url, timeout=30) as page:
        assert page.status == 200
        assert "<title>Viser</title>" in page.read().decode()


def test_the_skill_controls_set_the_policys_z(session):
    panel, radius = session.panel, session.player.run.radius
    panel.mode.value = "one skill for every world"
    panel.direction.value, panel.magnitude.value = 0.0, 1.0
    assert torch.allclose(_policy_skills(session), torch.tensor([[radius, 0.0]] * 2), atol=1e-4)
    panel.direction.value, panel.magnitude.value = 90.0, 0.5
    assert torch.allclose(_policy_skills(session), torch.tensor([[0.0, radius / 2]] * 2), atol=1e-4)
    panel.mode.value = "a spread of skills"
    assert torch.allclose(_policy_skills(session), torch.tensor([[0.0, radius / 2], [0.0, -radius / 2]]), atol=1e-4)


def test_the_goal_controls_set_z_to_the_latent_displacement_to_the_goal(session):
    from csd.goal import GoalController

    panel, run = session.panel, session.player.run
    phi = GoalController(run.encoder, run.position_columns, None, run.radius)
    panel.mode.value = "walk to a goal"
    assert panel.direction.disabled and not panel.goal_x.disabled
    skills = {}
    for x in (2.0, -2.0):
        panel.goal_x.value, panel.goal_y.value = x, 1.0
        skills[x] = _policy_skills(session)
        state = run.env.get_observations()["state"]
        with torch.inference_mode():
            want = phi(state, torch.tensor([[x, 1.0]] * 2))
        assert torch.allclose(skills[x], want, atol=1e-5)
    assert not torch.allclose(skills[2.0], skills[-2.0])


def _chromium() -> str:
    path = shutil.which("chromium")
    if path is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install -y chromium); .ci/run installs it")
    return path


def test_a_browser_draws_the_robots(session, tmp_path):
    shot = tmp_path / "play.png"
    subprocess.run([_chromium(), "--headless", "--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
                    "--virtual-time-budget=15000", "--window-size=1280,800", f"--screenshot={shot}", session.url],
                   check=True, capture_output=True, timeout=300)
    from PIL import Image

    image = np.asarray(Image.open(shot).convert("L"), dtype=np.float32)
    # The middle of the 3-D view, clear of the notifications, the control panel and the axes: the light ground
    # grid alone has no dark pixels there; the robots' grey bodies and their shadows do.
    h, w = image.shape
    view = image[int(0.3 * h):int(0.95 * h), int(0.2 * w):int(0.7 * w)]
    assert (view < 150).sum() > 500, f"no robot in the screenshot {shot}"


def _read_viser(path: Path) -> dict:
    """A .viser recording as viser's serializer writes it: the inner size, then zstd of (msgpack length, msgpack,
    binary buffers)."""
    import msgspec
    import zstandard

    data = path.read_bytes()
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=int.from_bytes(data[:8], "little"))
    length = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8:8 + length])


def test_a_recording_is_written_and_reads_back(tmp_path, capsys):
    pytest.importorskip("viser")
    from train.checkpoint import read_checkpoint, run_config

    path = tmp_path / "skills.viser"
    argv = ["play", "--checkpoint", CHECKPOINT, "--port", "0", "--mode", "goal", "--record", str(path), "--steps", "3"]
    assert main([*argv, *WORLDS]) == 0
    assert f"wrote {path} (3 steps)" in capsys.readouterr().out
    recording = _read_viser(path)
    dt = run_config(read_checkpoint(CHECKPOINT), CHECKPOINT).env.control.dt
    assert recording["durationSeconds"] == pytest.approx(3 * dt)
    names = {m.get("name", "") for _, m in recording["messages"]}
    assert any(n.startswith("/model/shapes/") for n in names) and "/goal/disc" in names
    moved = [t for t, m in recording["messages"]
             if m["type"] == "SceneNodeUpdateMessage" and "batched_wxyzs" in m["updates"]]
    # The robots' poses of every step; a frame's messages play from the end of the frame before it.
    assert np.unique(np.round(np.array(moved) / dt)).tolist() == [0, 1, 2]


def test_3d_skills_take_the_heading_and_goals_their_yaw():
    from csd.config import SkillConfig, TrainConfig
    from csd.learn.objectives import make_objective
    from train.evaluation.loading import untrained_run
    from train.play import Controls, Player

    cfg = TrainConfig(skill=SkillConfig(skill_dim=3))
    run = untrained_run(cfg, "cpu", num_envs=2)
    player = Player(run, make_objective(cfg.objective, cfg.env.episode_length),
                    Controls(direction_deg=180.0, magnitude=0.5, heading=0.6))
    z = player.apply_controls()["policy"][:, -3:]
    radius = cfg.skill.skill_radius
    assert torch.allclose(z, torch.tensor([[-0.4 * radius, 0.0, 0.3 * radius]] * 2), atol=1e-4)
    player.controls = Controls(mode="goal", goal=(1.0, -1.0, 90.0))
    assert torch.allclose(player.goal(), torch.tensor([[1.0, -1.0, math.pi / 2]] * 2))
    assert torch.allclose(player.apply_controls()["policy"][:, -3:],
                          player.goal_controller(run.env.get_observations()["state"], player.goal()))
