"""Videos rendered headless by Newton's GL viewer: ``csd play --video`` (a frame per step of the asked size, the
robots in it, the caption drawn into it, its checks before any step), the camera that follows the worlds,
``csd eval goal --video``, the clips of ``csd train --video-interval`` in the run directory and TensorBoard (and
no GL at all without it), and the README's GIF."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from csd.config import PlayConfig
from train.cli import main

REPO = Path(__file__).resolve().parent.parent
CHECKPOINT = str(REPO / "tests" / "data" / "anymal_model_1.pt")
WORLDS = ["--num-envs", "2", "--device", "cpu"]
WIDTH, HEIGHT = 160, 96
TINY = ["--device", "cpu", "--num-envs", "4", "--episode-length", "6", "--num-steps-per-env", "3",
        "--num-learning-epochs", "1", "--num-mini-batches", "1", "--encoder-epochs", "1", "--encoder-mini-batches", "1",
        "--actor-hidden", "16", "--critic-hidden", "16", "--encoder-hidden", "16", "--iterations", "4"]
"""A 4-world CPU training run of 4 quick iterations."""
GL_MODULES = ("pyglet", "OpenGL", "imageio_ffmpeg", "moviepy", "train.play")
GL_LIBRARIES = ("libEGL", "libGL", "libGLX", "libgbm")


def _decode(path: Path) -> tuple[np.ndarray, dict]:
    """Every frame of a video file (T, H, W, 3) uint8, by ffmpeg, and what ffmpeg says of the file."""
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return np.stack([np.frombuffer(f, dtype=np.uint8).reshape(h, w, 3) for f in reader]), meta


def test_a_video_has_one_frame_per_policy_step_of_the_asked_size(tmp_path, capsys):
    path = tmp_path / "new" / "skills.mp4"  # a folder that does not exist yet
    argv = ["play", "--checkpoint", CHECKPOINT, "--video", str(path), "--steps", "20", "--width", str(WIDTH),
            "--height", str(HEIGHT), *WORLDS]
    assert main(argv) == 0
    assert f"wrote {path} (20 steps)" in capsys.readouterr().out
    frames, meta = _decode(path)
    assert frames.shape == (20, HEIGHT, WIDTH, 3)
    assert meta["fps"] == pytest.approx(50.0)  # the policy's 50 Hz: real time
    assert frames.std(axis=0).max() > 0  # it moves


@pytest.fixture(scope="module")
def filming(tmp_path_factory):
    """A headless ``csd play --video`` session of 2 worlds of the test checkpoint, its scene drawn once."""
    from train.play import Session

    folder = tmp_path_factory.mktemp("video")
    s = Session(PlayConfig(checkpoint=CHECKPOINT, num_envs=2, device="cpu", video=str(folder / "clip.mp4"),
                           width=WIDTH, height=HEIGHT))
    s.frame(None)
    yield s
    s.close()


def _pixels(viewer, points: np.ndarray) -> np.ndarray:
    """Where ``points`` (N, 3) [m] fall in the viewer's frames, (N, 2) x right, y down [px]."""
    camera = viewer.camera
    view = np.asarray(camera.get_view_matrix()).reshape(4, 4).T  # pyglet's matrices are column-major
    projection = np.asarray(camera.get_projection_matrix()).reshape(4, 4).T
    clip = (projection @ view @ np.concatenate((points, np.ones((len(points), 1))), axis=1).T).T
    ndc = clip[:, :2] / clip[:, 3:]
    return np.stack(((ndc[:, 0] + 1) / 2 * WIDTH, (1 - ndc[:, 1]) / 2 * HEIGHT), axis=1)


def test_the_robots_are_in_the_frames_where_they_stand(filming):
    viewer = filming.viewer
    filming.frame(None)
    with_robots = viewer.get_frame().numpy().astype(int)
    viewer.show_visual, viewer.show_static = False, True  # the ground (static) alone
    try:
        filming.frame(None)
        scene = viewer.get_frame().numpy().astype(int)
    finally:
        viewer.show_visual, viewer.show_static = True, False
    changed = np.abs(with_robots - scene).sum(axis=2) > 30
    bases = _pixels(viewer, filming.trails.offsets + filming.player.base_positions())
    assert changed.sum() > 50
    ys, xs = np.nonzero(changed)
    for x, y in bases:
        assert 0 <= x < WIDTH and 0 <= y < HEIGHT
        near = (np.abs(xs - x) < 12) & (np.abs(ys - y) < 12)
        assert near.sum() > 10, f"no robot drawn around its base at ({x:.0f}, {y:.0f}) px"
    # and nothing else changed: every changed pixel lies near one of the robots
    nearest = np.min(np.hypot(xs[:, None] - bases[:, 0], ys[:, None] - bases[:, 1]), axis=1)
    assert (nearest < 30).all()


def test_the_caption_is_written_into_the_frame_above_the_scene(filming):
    from train.play.video import draw_caption

    filming.frame(None)
    raw = filming.viewer.get_frame().numpy()
    captioned = filming.capture()
    assert filming.caption == ["anymal_c, ours 2-D, anymal_model_1.pt, iteration 1", "skill 0°, ‖z‖ 1.00 R in every world"]
    rows = np.nonzero((captioned != raw).any(axis=(1, 2)))[0]
    band = rows.max() + 1
    assert rows.tolist() == list(range(band)) and band < HEIGHT // 2  # a band across the top, the scene below it
    assert np.array_equal(captioned[band:], raw[band:])
    white = (captioned[:band] > 200).all(axis=2).sum()
    assert white > 100 and (raw[:band] > 200).all(axis=2).sum() < white / 10
    other = draw_caption(raw, ["lsd 3-D, untrained", "a spread of skills from 90°"])
    assert not np.array_equal(other[:band], captioned[:band])  # the words, not just a band


def test_bad_video_files_and_no_egl_are_one_line_before_any_step(tmp_path, capsys, monkeypatch):
    import newton.viewer

    from train.play import Player

    def no_step(self):
        raise AssertionError("stepped before the check")

    monkeypatch.setattr(Player, "step", no_step)
    (tmp_path / "notes.txt").write_text("")
    (tmp_path / "taken.mp4").mkdir()
    cases = [(tmp_path / "skills.avi", "PlayConfig.video: writes .mp4 or .gif files"),
             (tmp_path / "notes.txt" / "skills.mp4", "--video: cannot create"),
             (tmp_path / "taken.mp4", "a folder")]
    for path, says in cases:
        assert main(["play", "--checkpoint", CHECKPOINT, "--video", str(path), *WORLDS]) == 2
        err = capsys.readouterr().err
        assert err.startswith("csd: error: ") and err.count("\n") == 1 and says in err, err

    def no_egl(*args, **kwargs):
        raise ImportError('Library "EGL" not found.')

    monkeypatch.setattr(newton.viewer, "ViewerGL", no_egl)
    assert main(["play", "--checkpoint", CHECKPOINT, "--video", str(tmp_path / "skills.mp4"), *WORLDS]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "EGL" in err and "apt-get install libegl1" in err, err
    assert not (tmp_path / "skills.mp4").exists()


class _Camera:
    """A stand-in viewer that keeps where the camera was set."""

    def __init__(self) -> None:
        self.positions: list[np.ndarray] = []

    def set_camera(self, pos, pitch, yaw):
        self.positions.append(np.array([pos[0], pos[1], pos[2]]))


def test_the_camera_follows_the_worlds_smoothly_and_keeps_them_all_in_view():
    from train.play.viewers import CAMERA_DISTANCE, FOLLOW_SECONDS, FollowCamera

    rng = np.random.default_rng(0)
    offsets = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 4.0, 0.0], [4.0, 4.0, 0.0]], dtype=np.float32)
    viewer, dt = _Camera(), 0.02
    base = rng.normal(size=(4, 3)).astype(np.float32)
    camera = FollowCamera(viewer, offsets, dt, base)
    start = viewer.positions[-1]
    walked = base + np.array([6.0, -3.0, 0.5], dtype=np.float32)  # all robots 6 m along x, 3 m back in y
    camera.follow(walked)
    first = viewer.positions[-1] - start
    ease = 1 - np.exp(-dt / FOLLOW_SECONDS)
    assert np.allclose(first[:2], ease * np.array([6.0, -3.0]), atol=1e-4)  # a step of the way, no jump
    for _ in range(round(20 * FOLLOW_SECONDS / dt)):
        camera.follow(walked)
    assert np.allclose(viewer.positions[-1] - start, [6.0, -3.0, 0.0], atol=1e-3)  # there, at the same height
    # Worlds that walk apart: the camera backs off by their spread.
    apart = walked.copy()
    apart[1, 0] += 10.0
    for _ in range(round(20 * FOLLOW_SECONDS / dt)):
        camera.follow(apart)
    middle = (offsets[:, :2] + apart[:, :2]).mean(axis=0)
    extent = np.ptp(offsets[:, :2] + apart[:, :2], axis=0).max()
    assert np.linalg.norm(viewer.positions[-1] - np.append(middle, 0.0)) == pytest.approx(
        CAMERA_DISTANCE + extent, rel=1e-3)


def _of_hue(image: np.ndarray, rgb: tuple[float, float, float]) -> int:
    """Pixels of ``image`` (H, W, 3) strongly coloured with the hue of ``rgb``."""
    chroma = image - image.mean(axis=2, keepdims=True)
    want = np.asarray(rgb) - np.mean(rgb)
    strength = np.linalg.norm(chroma, axis=2)
    return int(((chroma @ want > 0.9 * strength * np.linalg.norm(want)) & (strength > 30)).sum())


def test_eval_goal_video_draws_each_goal(tmp_path, capsys):
    from train.play.viewers import GOAL_COLOR

    path = tmp_path / "goal.gif"
    assert main(["eval", "goal", "--checkpoint", CHECKPOINT, "--device", "cpu", "--out", str(tmp_path / "eval"),
                 "--ring", "2", "--goal-time", "0.1", "--video", str(path)]) == 0
    assert f"wrote {path}" in capsys.readouterr().out
    frames, meta = _decode(path)
    look = PlayConfig()
    assert frames.shape == (6, look.height, look.width, 3)  # s_0 and the 5 steps of 0.1 s
    assert all(_of_hue(f.astype(float), GOAL_COLOR) > 200 for f in frames)
    assert (tmp_path / "eval" / "goal.json").is_file()


@pytest.fixture(scope="module")
def clip_run(tmp_path_factory):
    """A 4-world CPU run of 4 iterations with a clip every 2 iterations, in this process."""
    run = tmp_path_factory.mktemp("clips") / "run"
    assert main(["train", *TINY, "--video-interval", "2", "--video-length", "5", "--run-dir", str(run)]) == 0
    return run


@pytest.mark.slow
def test_training_writes_a_clip_every_interval_into_the_run_and_tensorboard(clip_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from train import run_dir as rd

    clips = sorted((clip_run / "videos").glob("*.mp4"))
    assert clips == [rd.clip(clip_run, 2), rd.clip(clip_run, 4)]
    look = PlayConfig()
    for clip in clips:
        assert _decode(clip)[0].shape == (5, look.height, look.width, 3)
    events = EventAccumulator(str(clip_run), size_guidance={"images": 0})
    events.Reload()
    videos = events.Images(rd.VIDEO_TAG)
    assert [v.step for v in videos] == [2, 4]
    assert all((v.width, v.height) == (look.width // 2, look.height // 2) for v in videos)
    assert all(v.encoded_image_string.startswith(b"GIF8") for v in videos)


@pytest.mark.slow
def test_a_run_without_clips_loads_no_gl_and_trains_as_one_with_them(clip_run, tmp_path):
    run = tmp_path / "run"
    script = f"""
import sys
from train.cli import main
code = main({["train", *TINY, "--run-dir", str(run)]!r})
modules = sorted(m for m in sys.modules if m.split(".")[0] in {GL_MODULES!r} or m.startswith({GL_MODULES!r}))
libraries = sorted({{line.split("/")[-1].strip() for line in open("/proc/self/maps")
                     if line.split("/")[-1].startswith({GL_LIBRARIES!r})}})
print("loaded:", modules, libraries)
sys.exit(code or bool(modules or libraries))
"""
    done = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert "loaded: [] []" in done.stdout
    assert not (run / "videos").exists()
    # The clips' worlds, eval mode and random streams leave the training as it would have been without them.
    with_clips = torch.load(clip_run / "model_4.pt", weights_only=False)
    without = torch.load(run / "model_4.pt", weights_only=False)
    for key in ("actor_state_dict", "encoder_state_dict"):
        for name, value in without[key].items():
            assert torch.equal(with_clips[key][name], value), f"{key}.{name}"


README_GIF = re.compile(r"^\s+(csd play .*--video (\S+\.gif).*)$", re.MULTILINE)
"""The README's command that makes its GIF."""


@pytest.mark.slow
def test_the_readme_shows_a_gif_under_2_mb_that_its_command_makes(tmp_path):
    readme = (REPO / "README.md").read_text()
    found = README_GIF.search(readme)
    assert found, "no `csd play ... --video FILE.gif` command in README.md"
    command, gif = found.group(1), found.group(2)
    assert "![" in readme.split("\n## ")[0] and f"({gif})" in readme.split("\n## ")[0]  # shown at the top
    shipped = REPO / gif
    assert shipped.is_file() and shipped.stat().st_size < 2 * 1024 * 1024
    argv = shlex.split(command)[1:]
    made = tmp_path / "made.gif"
    argv[argv.index("--video") + 1] = str(made)
    assert main(argv) == 0
    ours, theirs = _decode(shipped)[0].astype(float), _decode(made)[0]
    assert ours.shape == theirs.shape
    # The same policy, worlds and words rendered again: the same pictures, up to another GL driver's rasterising.
    difference = np.abs(ours - theirs)
    band = ours.shape[1] // 6  # the caption's rows, where other words would differ most
    assert difference.mean(axis=(1, 2, 3)).max() < 2.0 and difference[:, :band].mean(axis=(1, 2, 3)).max() < 2.0
