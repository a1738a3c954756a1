"""Videos of the worlds: Newton's GL viewer rendering without a window (OpenGL through EGL, on the CPU device
too), a caption drawn into every frame, and ffmpeg (imageio-ffmpeg's own binary) encoding the frames as H.264 in
an mp4 or as an animated GIF. The camera that follows the worlds is :class:`train.play.viewers.FollowCamera`.

Nothing here is imported unless a video is asked for: pyglet and the GL libraries load only then.
"""

from __future__ import annotations

import functools
import importlib
import os
from pathlib import Path

import numpy as np

from csd.checks import writable_folder
from csd.config.play import VIDEO_SUFFIXES

VIDEO_INSTALL = "pip install pyglet imageio-ffmpeg (in a csd checkout: pip install -e '.[viewer]')"
"""What installs the packages that render and encode a video."""
EGL_INSTALL = "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri"
"""What installs Mesa's EGL on Debian, which renders without a display."""
CAPTION_HEIGHT = 0.045
"""Caption font size as a fraction of the frame height."""
CAPTION_MIN_PX = 7
"""[px] the smallest font a caption line shrinks to so that it fits the frame's width."""
CAPTION_BAND = (0, 0, 0, 150)
"""RGBA of the band behind the caption, so it reads on the sky and the ground alike."""
GIF_FILTER = "split[a][b];[a]palettegen=stats_mode=diff[p];[b][p]paletteuse=dither=bayer:bayer_scale=4"
"""ffmpeg's filter for a GIF: one palette made for the whole clip (its default palette bands the sky)."""


def check_video(path: str | Path, what: str) -> Path:
    """``path`` once it is known that a video can be written there and the packages that make one are installed;
    else a ValueError naming ``what`` (the flag). EGL itself is checked by :func:`headless_viewer`."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"{what} {path}: writes {' or '.join(VIDEO_SUFFIXES)} files")
    if path.is_dir() or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"{what} {path}: {'a folder' if path.is_dir() else 'not writable'}")
    writable_folder(path.resolve().parent, what, create=False)
    for package in ("pyglet", "imageio_ffmpeg"):
        try:
            importlib.import_module(package)
        except ImportError as e:
            raise ValueError(f"{what} needs the {package} package: {VIDEO_INSTALL}") from e
    return path


def headless_viewer(width: int, height: int, what: str):
    """Newton's ViewerGL drawing frames of ``width`` × ``height`` px without a window; a ValueError naming
    ``what`` when this machine cannot (no EGL)."""
    try:
        import pyglet
    except ImportError as e:
        raise ValueError(f"{what} needs the pyglet package: {VIDEO_INSTALL}") from e
    # pyglet chooses EGL and windows it never shows when pyglet.window is first imported, which ViewerGL does.
    pyglet.options["headless"] = True
    from newton.viewer import ViewerGL

    try:
        return ViewerGL(width=width, height=height, headless=True)
    except Exception as e:  # whatever pyglet or the driver raises without EGL
        why = " ".join(f"{type(e).__name__}: {e}".split())
        raise ValueError(f"{what} renders through OpenGL's EGL, which this machine lacks ({why}); on Debian: "
                         f"{EGL_INSTALL}") from e


@functools.lru_cache(maxsize=16)
def _font(size: int):
    import matplotlib
    from PIL import ImageFont

    # matplotlib's DejaVu Sans: it has the captions' φ, ‖ and °, which Pillow's own font lacks.
    return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"), size)


def draw_caption(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 with ``lines`` written across its top on a dark band, each line shrunk to fit
    the width; a new array."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(frame)
    height, width = frame.shape[:2]
    margin = max(2, round(height * CAPTION_HEIGHT / 3))
    fonts = []
    for line in lines:
        size = max(CAPTION_MIN_PX, round(height * CAPTION_HEIGHT))
        while size > CAPTION_MIN_PX and _font(size).getlength(line) > width - 2 * margin:
            size -= 1
        fonts.append(_font(size))
    draw = ImageDraw.Draw(image, "RGBA")
    rows = [font.getbbox("Ag‖")[3] for font in fonts]
    draw.rectangle((0, 0, width, sum(rows) + margin * (len(lines) + 1)), fill=CAPTION_BAND)
    y = margin
    for line, font, row in zip(lines, fonts, rows):
        draw.text((margin, y), line, font=font, fill=(255, 255, 255))
        y += row + margin
    return np.asarray(image)


class VideoWriter:
    """Frames (H, W, 3) uint8 of ``width`` × ``height`` px at ``fps`` into ``path``, by ffmpeg as they come:
    H.264 (yuv420p, which every player plays) in an mp4, or a GIF with a palette of its own (:data:`GIF_FILTER`),
    looping. The folder of ``path`` is created if missing. The frames go to a hidden file beside ``path`` that
    replaces it when closed, so a file of that name stays whole until then."""

    def __init__(self, path: str | Path, width: int, height: int, fps: float) -> None:
        import imageio_ffmpeg

        self.path, self.frames = Path(path), 0
        self.path.parent.mkdir(parents=True, exist_ok=True)  # ffmpeg does not, and says so only when closed
        self._partial = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")
        if self.path.suffix.lower() == ".gif":
            options = {"codec": "gif", "pix_fmt_out": "pal8", "quality": None,
                       "output_params": ["-vf", GIF_FILTER, "-loop", "0"]}
        else:
            options = {"codec": "libx264", "pix_fmt_out": "yuv420p", "output_params": ["-movflags", "+faststart"]}
        self._encoder = imageio_ffmpeg.write_frames(str(self._partial), (width, height), fps=fps, macro_block_size=1,
                                                    ffmpeg_log_level="error", **options)
        self._encoder.send(None)

    def write(self, frame: np.ndarray) -> None:
        self._encoder.send(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self) -> None:
        """Finish the file (ffmpeg writes a GIF's palette and an mp4's index only now) with the frames so far."""
        self._encoder.close()
        os.replace(self._partial, self.path)
