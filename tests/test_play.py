"""``csd play``: the viewers, the page's controls as the policy sees them, the trails and plots, recordings, and
the page driven in a real browser."""

from __future__ import annotations

import contextlib
import io
import math
import os
import shutil
import signal
import socket
import sys
import threading
import time
import urllib.request
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from csd.config import PlayConfig
from train.cli import main
from train.signals import StopSignals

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
    from train.play import Player

    monkeypatch.setitem(sys.modules, "viser", None)  # an install without the viewer extra
    step, taken = Player.step, []

    def step_then_terminate(self):
        taken.append(step(self))
        if len(taken) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return taken[-1]

    monkeypatch.setattr(Player, "step", step_then_terminate)
    assert main(["play", "--viewer", "null", "--checkpoint", "", *WORLDS]) == 128 + signal.SIGTERM
    assert len(taken) == 2 and all(math.isfinite(t.speed) and math.isfinite(t.intrinsic_reward) for t in taken)
    assert all(t.goal_distance is None and t.restarted.shape == (2,) for t in taken)
    assert "playing an untrained policy" in capsys.readouterr().err


def test_without_a_checkpoint_play_opens_the_shipped_policy_on_its_own_robot_only():
    from csd.policies import SHIPPED, SHIPPED_FILE
    from train.play.session import open_policy

    assert PlayConfig().checkpoint == SHIPPED
    run = open_policy(PlayConfig(num_envs=1, device="cpu"))
    assert run.path == SHIPPED_FILE and run.config.env.scene.robot == "anymal_c"
    assert run.config.objective.method == "ours" and run.config.skill.skill_dim == 2
    with pytest.raises(ValueError, match="--robot go2: the policy csd ships walks the anymal_c; pass --checkpoint ''"):
        open_policy(PlayConfig(num_envs=1, device="cpu", robot="go2"))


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


class _Lines:
    """A stand-in viewer that keeps what ``log_lines`` drew last, by name."""

    device = "cpu"

    def __init__(self) -> None:
        self.drawn: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray | None]] = {}

    def log_lines(self, name, starts, ends, colors, width=0.01, hidden=False):
        colors = colors.numpy() if hasattr(colors, "numpy") else colors
        self.drawn[name] = (starts.numpy(), ends.numpy(), colors)


def test_trails_follow_each_base_and_start_over_with_its_world():
    from train.play.viewers import GROUND_LIFT, TRAIL_COLORS, TRAIL_EVERY, Trails

    rng = np.random.default_rng(0)
    offsets = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 4.0, 0.0]], dtype=np.float32)
    viewer, dt = _Lines(), 0.02
    path = rng.normal(size=(40, 3, 3)).astype(np.float32)
    trails = Trails(viewer, offsets, dt, path[0])
    for base in path[1:]:
        trails.step(base, np.zeros(3, dtype=bool))
    trails.draw()
    starts, ends, colors = viewer.drawn["/trails"]
    segments = len(starts) // 3
    starts, ends = starts.reshape(3, segments, 3), ends.reshape(3, segments, 3)
    # Each world's points in the view: where it spawned, the bases of every TRAIL_EVERY-th step, the base now.
    taken = [t for t in range(1, 40) if t % TRAIL_EVERY == 0]
    want = np.concatenate((np.repeat(path[:1], segments + 1, axis=0), path[taken], path[-1:]))[-(segments + 1):]
    want = want.transpose(1, 0, 2)
    want = want.copy()
    want[..., :2] += offsets[:, None, :2]
    want[..., 2] = offsets[:, None, 2] + GROUND_LIFT
    assert np.allclose(starts, want[:, :-1], atol=1e-6) and np.allclose(ends, want[:, 1:], atol=1e-6)
    assert np.allclose(colors.reshape(3, segments, 3), np.array(TRAIL_COLORS[:3])[:, None], atol=1e-6)
    restarted = np.array([False, True, False])
    trails.step(path[0], restarted)
    trails.draw()
    starts, ends, _ = viewer.drawn["/trails"]
    assert len(starts) == 3 * segments  # a fixed number of segments, updated in place
    world1 = np.concatenate((starts.reshape(3, segments, 3)[1], ends.reshape(3, segments, 3)[1]))
    assert np.allclose(world1[:, :2], path[0, 1, :2] + offsets[1, :2], atol=1e-6)
    assert np.allclose(ends.reshape(3, segments, 3)[[0, 2], -1, :2], path[0, [0, 2], :2] + offsets[[0, 2], :2])


def test_the_labels_say_what_the_worlds_are_asked_to_do():
    from train.play import Controls
    from train.play.panel import describe_controls, speed_text, world_skills

    def player(**prior):
        prior = {"discrete": False, "distribution": "gaussian", "width": 2, "radius": 2.0, **prior}
        return SimpleNamespace(prior=SimpleNamespace(**prior), has_heading=prior["width"] == 3,
                               env=SimpleNamespace(num_envs=4))

    assert describe_controls(player(), Controls(direction_deg=-270.0, magnitude=0.5)) == \
        "skill 90°, ‖z‖ 0.50 R in every world"
    assert describe_controls(player(distribution="sphere", width=3), Controls(heading=0.25)) == \
        "skill 0°, heading 0.25 in every world"
    assert describe_controls(player(), Controls(mode="goal", goal=(1.25, -2.0))) == \
        "walking to the goal (1.2, -2.0) m"
    assert describe_controls(player(width=3), Controls(mode="goal", goal=(1.0, 0.0, 450.0))).endswith("yaw 90°")
    assert world_skills(player(), Controls(mode="spread", direction_deg=45.0)) == \
        ["skill 45°", "skill 135°", "skill -135°", "skill -45°"]
    assert world_skills(player(discrete=True, width=3), Controls(mode="spread")) == \
        ["skill 0", "skill 1", "skill 2", "skill 0"]
    assert speed_text(9.6, 0.02) == "**9.6 steps/s**, 0.19× real time" and speed_text(None, 0.02) == "paused"


class _Gui:
    """A stand-in for viser's GUI API that keeps the charts it makes."""

    def __init__(self) -> None:
        self.charts: list[SimpleNamespace] = []

    def add_folder(self, label, order=None):
        return contextlib.nullcontext()

    def add_uplot(self, data, series, **kw):
        self.charts.append(SimpleNamespace(data=data, series=series, visible=True, **kw))
        return self.charts[-1]


def test_plots_get_finite_values_against_sim_time_and_hide_the_distance_outside_goal_mode():
    pytest.importorskip("viser")
    from train.play import Telemetry
    from train.play.panel import PLOT_SECONDS, LivePlots

    gui, dt, none = _Gui(), 0.02, np.zeros(2, dtype=bool)
    plots = LivePlots(gui, dt)
    rng = np.random.default_rng(1)
    values = rng.normal(size=(600, 2))
    values[::7, 0] = math.nan
    for k, (speed, r) in enumerate(values):
        plots.add((k + 1) * dt, Telemetry(speed, r, None, none))
    charts = {c.series[1]["label"]: c for c in gui.charts}
    assert sorted(charts) == ["base speed [m/s]", "r_int"]  # no distance chart outside goal mode
    speed, r_int = charts["base speed [m/s]"], charts["r_int"]
    window = round(PLOT_SECONDS / dt)
    times = (np.arange(600) + 1) * dt
    finite = np.isfinite(values[:, 0])
    assert np.allclose(speed.data[0], times[finite][-window:])
    assert np.allclose(speed.data[1], values[finite, 0][-window:])
    assert np.allclose(r_int.data[0], times[-window:]) and np.allclose(r_int.data[1], values[-window:, 1])
    for k in range(3):
        plots.add(12.0 + k * dt, Telemetry(0.1, 0.2, 2.0 - k, none))
    distance = gui.charts[-1]
    assert distance.series[1]["label"] == "distance to goal [m]"
    assert distance.visible and np.allclose(distance.data[0], 12.0 + np.arange(3) * dt)
    assert np.allclose(distance.data[1], [2.0, 1.0, 0.0])
    plots.add(13.0, Telemetry(0.1, 0.2, None, none))
    assert not distance.visible and len(distance.data[0]) == 3  # hidden, never sent empty data
    plots.add(14.0, Telemetry(0.1, 0.2, 1.5, none))
    assert distance.visible and distance.data[0].tolist() == [14.0] and distance.data[1].tolist() == [1.5]
    for chart in gui.charts:
        assert all(np.isfinite(a).all() for a in chart.data)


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
    assert not panel.direction.visible and panel.goal_x.visible
    skills = {}
    for x in (2.0, -2.0):
        panel.goal_x.value, panel.goal_y.value = x, 1.0
        skills[x] = _policy_skills(session)
        state = run.env.get_observations()["state"]
        with torch.inference_mode():
            want = phi(state, torch.tensor([[x, 1.0]] * 2))
        assert torch.allclose(skills[x], want, atol=1e-5)
    assert not torch.allclose(skills[2.0], skills[-2.0])


def test_the_panel_puts_csds_controls_first_and_newtons_display_options_last_and_closed(session):
    from train.play.viewers import OFF_FOR_LEGGED_ROBOTS

    viewer, panel = session.viewer, session.panel
    assert all(getattr(viewer, option) is False for option in OFF_FOR_LEGGED_ROBOTS)
    assert viewer.show_contacts is False and viewer.show_visual and viewer.show_ground
    gui = viewer.server.gui

    def folder(handle):
        return gui._container_handle_from_uuid[handle._impl.parent_container_id]

    controls, plots = folder(panel.mode), panel.plots.folder
    simulation = folder(viewer._simulation_gui_handles["pause"])
    visualization = folder(viewer._viewer_option_handles["show_contacts"])
    assert controls.order < plots.order < simulation.order < visualization.order
    assert controls.expand_by_default and plots.expand_by_default and not visualization.expand_by_default


def test_plots_show_every_step_and_only_goal_mode_the_distance(session):
    p, panel = session.player, session.panel
    panel.mode.value = "one skill for every world"
    for _ in range(3):
        p.controls = panel.controls()
        session.frame(p.step())
    charts = {c.series[1]["label"]: c for c in panel.plots.charts.values()}
    speed = charts["base speed [m/s]"]
    assert np.allclose(speed.data[0][-3:], p.time - p.run.dt * np.arange(2, -1, -1))
    assert "distance to goal [m]" not in charts or not charts["distance to goal [m]"].visible
    panel.mode.value = "walk to a goal"
    p.controls = panel.controls()
    session.frame(p.step())
    distance = {c.series[1]["label"]: c for c in panel.plots.charts.values()}["distance to goal [m]"]
    assert distance.visible and distance.data[0].tolist() == [pytest.approx(p.time)]
    assert np.isfinite(distance.data[1]).all()


def _chromium() -> str:
    path = shutil.which("chromium")
    if path is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install -y chromium); .ci/run installs it")
    return path


VIEWPORT = {"width": 1400, "height": 900}
"""A laptop's browser window."""
WAIT_MS = 120_000
"""[ms] the most a browser test waits for the page to show what it waits for (a slow CPU draws in software)."""


@pytest.fixture(scope="module")
def browser():
    """Debian's Chromium, headless, driven by Playwright (no browser download)."""
    chromium = _chromium()
    sync_api = pytest.importorskip("playwright.sync_api", reason="no playwright (pip install -e '.[test]')")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium,
                               args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"])
        yield b
        b.close()


@contextlib.contextmanager
def _page(browser, session):
    """The page at a laptop's size once the controls have arrived (until then viser shows its own settings)."""
    page = browser.new_page(viewport=VIEWPORT)
    page.set_default_timeout(WAIT_MS)
    try:
        page.goto(session.url)
        page.get_by_label("mode", exact=True).wait_for()
        yield page
    finally:
        page.close()


@contextlib.contextmanager
def _running(session):
    """``session`` stepping and drawing in real time, as ``csd play`` does, until the block ends."""
    signals = StopSignals()
    thread = threading.Thread(target=session.run, args=(signals,), daemon=True)
    thread.start()
    try:
        yield
    finally:
        signals.signum = signal.SIGTERM
        thread.join(timeout=60)
    assert not thread.is_alive()


def _until(condition, what: str, seconds: float = WAIT_MS / 1000) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, f"waited {seconds:g} s for {what}"
        time.sleep(0.05)


def _choose(page, mode: str) -> None:
    page.get_by_label("mode", exact=True).click()
    page.get_by_role("option", name=mode).click()


DRAWN_PLOT = """label => Object.values(window.__viserTestpoints?.uplots ?? {}).some(({chart}) =>
    chart.series[1]?.label === label && chart.data[0].length > 1 && Number.isFinite(chart.scales.x.min)
    && Number.isFinite(chart.scales.x.max) && chart.scales.x.max > chart.scales.x.min)"""
"""Whether the page's chart of ``label`` has data and a finite x range, i.e. draws."""


def test_the_page_shows_the_mode_control_and_a_moving_plot_without_scrolling(session, browser):
    session.panel.mode.value = "one skill for every world"
    with _running(session), _page(browser, session) as page:
        page.wait_for_function(DRAWN_PLOT, arg="base speed [m/s]")
        shown = [page.get_by_label("mode", exact=True), page.get_by_text("direction [deg]", exact=True),
                 page.get_by_role("slider").first, page.locator(".uplot").first]
        for handle in shown:
            box = handle.bounding_box()
            assert box is not None and 0 <= box["y"] and box["y"] + box["height"] <= VIEWPORT["height"], box
        assert page.get_by_text("steps/s").is_visible()
        assert page.get_by_text("Visualization").is_visible() and not page.get_by_text("Show Contacts").is_visible()


def test_goal_mode_and_a_typed_goal_change_the_policys_z_and_show_the_goal(session, browser):
    p = session.player
    session.panel.mode.value = "one skill for every world"
    session.panel.goal_x.value, session.panel.goal_y.value = 2.0, 0.0
    with _running(session), _page(browser, session) as page:
        _choose(page, "walk to a goal")
        _until(lambda: p.controls.mode == "goal", "goal mode")
        steps = p.steps
        _until(lambda: p.steps > steps + 2, "steps in goal mode")
        before = p.z
        page.wait_for_function("() => window.__viserSceneTree.getState()['/goal/disc']?.effectiveVisibility")
        goal_x = page.get_by_label("goal x [m]")
        goal_x.fill("-1.5")
        goal_x.press("Enter")
        _until(lambda: p.controls.goal[0] == -1.5, "the typed goal")
        steps = p.steps
        _until(lambda: p.steps > steps + 2, "steps towards the typed goal")
        after = p.z
    assert not torch.allclose(before, after, atol=1e-3 * p.run.radius)


def test_after_300_steps_of_one_skill_goal_mode_draws_the_distance_plot(session, browser):
    p, panel = session.player, session.panel
    panel.mode.value = "one skill for every world"
    p.controls = panel.controls()
    for _ in range(300):
        session.frame(p.step())
    with _running(session), _page(browser, session) as page:
        _choose(page, "walk to a goal")
        page.wait_for_function(DRAWN_PLOT, arg="distance to goal [m]")
        for label in ("base speed [m/s]", "r_int"):
            assert page.evaluate(DRAWN_PLOT, label)


def _of_hue(image: np.ndarray, rgb: tuple[float, float, float]) -> int:
    """Pixels of ``image`` (H, W, 3) coloured, with the hue of ``rgb`` (the browser may draw it lighter)."""
    chroma = image - image.mean(axis=2, keepdims=True)
    want = np.asarray(rgb) - np.mean(rgb)
    strength = np.linalg.norm(chroma, axis=2)
    return int(((chroma @ want > 0.9 * strength * np.linalg.norm(want)) & (strength > 30)).sum())


def test_a_screenshot_shows_the_robots_and_their_trails(session, browser, tmp_path):
    from PIL import Image

    from train.play.viewers import TRAIL_COLORS

    p = session.player
    session.reset()
    session.panel.mode.value = "one skill for every world"
    spawn = p.base_positions()
    # A walk the untrained test policy does not make: 2 m along x in world 0 and along y in world 1.
    for t in np.linspace(0.0, 2.0, 60):
        session.trails.step(spawn + np.array([[t, 0.0, 0.0], [0.0, t, 0.0]], dtype=np.float32), np.zeros(2, bool))
    session.frame(None)
    with _page(browser, session) as page:
        page.wait_for_function("() => window.__viserSceneTree.getState()['/trails']?.effectiveVisibility")

        def scene() -> np.ndarray:
            shot = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB"), dtype=np.float32)
            h, w, _ = shot.shape
            return shot[int(0.2 * h):int(0.9 * h), int(0.15 * w):int(0.7 * w)]  # clear of the panel and notices

        def trails() -> bool:
            shot = scene()
            Image.fromarray(shot.astype(np.uint8)).save(tmp_path / "scene.png")
            return all(_of_hue(shot, c) > 150 for c in TRAIL_COLORS[:2])

        _until(trails, f"both trails in the screenshot {tmp_path / 'scene.png'}")
        gray = scene().mean(axis=2)
        # The light ground grid alone has no dark pixels there; the robots' grey bodies and their shadows do.
        assert (gray < 150).sum() > 500, "no robot in the screenshot"
    session.reset()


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

    path = tmp_path / "new" / "skills.viser"  # a folder that does not exist yet
    argv = ["play", "--checkpoint", CHECKPOINT, "--port", "0", "--mode", "goal", "--record", str(path), "--steps", "3"]
    assert main([*argv, *WORLDS]) == 0
    assert f"wrote {path} (3 steps)" in capsys.readouterr().out
    recording = _read_viser(path)
    dt = run_config(read_checkpoint(CHECKPOINT), CHECKPOINT).env.control.dt
    assert recording["durationSeconds"] == pytest.approx(3 * dt)
    names = {m.get("name", "") for _, m in recording["messages"]}
    assert any(n.startswith("/model/shapes/") for n in names) and "/goal/disc" in names and "/trails" in names
    titles = [m.get("props", m.get("updates", {})).get("text") for _, m in recording["messages"]
              if m.get("name") == "/csd/title"]
    assert titles and titles[-1] == "anymal_c, ours 2-D, anymal_model_1.pt, iteration 1 · walking to the goal (2.0, 0.0) m"
    moved = [t for t, m in recording["messages"]
             if m["type"] == "SceneNodeUpdateMessage" and "batched_wxyzs" in m["updates"]]
    # The robots' poses of every step; a frame's messages play from the end of the frame before it.
    assert np.unique(np.round(np.array(moved) / dt)).tolist() == [0, 1, 2]


def test_3d_skills_take_the_heading_and_goals_their_yaw():
    from csd.config import SkillConfig, TrainConfig
    from train.evaluation.loading import untrained_run
    from train.play import Controls, Player

    cfg = TrainConfig(skill=SkillConfig(skill_dim=3))
    run = untrained_run(cfg, "cpu", num_envs=2)
    player = Player(run, Controls(direction_deg=180.0, magnitude=0.5, heading=0.6))
    z = player.apply_controls()["policy"][:, -3:]
    radius = cfg.skill.skill_radius
    assert torch.allclose(z, torch.tensor([[-0.4 * radius, 0.0, 0.3 * radius]] * 2), atol=1e-4)
    player.controls = Controls(mode="goal", goal=(1.0, -1.0, 90.0))
    assert torch.allclose(player.goal(), torch.tensor([[1.0, -1.0, math.pi / 2]] * 2))
    assert torch.allclose(player.apply_controls()["policy"][:, -3:],
                          player.goal_controller(run.env.get_observations()["state"], player.goal()))
