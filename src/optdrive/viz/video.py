"""Write RGB frames to a GIF (Pillow) or an MP4 (imageio-ffmpeg).

The file appears atomically: frames go to a temporary file in the target's folder, which
then replaces the target (os.replace), so a reader never sees a half-written video.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from optdrive.runtime.files import atomic_path

__all__ = ["VIDEO_EXTENSIONS", "check_video_path", "write_video"]

VIDEO_EXTENSIONS = (".gif", ".mp4")


def check_video_path(path) -> Path:
    """`path` as a Path after checking its extension and, for MP4, that ffmpeg is there.

    Raises ValueError for an unknown extension and ImportError for MP4 without
    imageio-ffmpeg, before any frame is rendered.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in VIDEO_EXTENSIONS:
        raise ValueError(
            f"path={str(path)!r}: unknown video extension {ext!r}; use one of {VIDEO_EXTENSIONS}"
        )
    if ext == ".mp4" and importlib.util.find_spec("imageio_ffmpeg") is None:
        raise ImportError(
            f"writing {str(path)!r}: MP4 output needs the imageio-ffmpeg package; install it "
            "with `pip install 'optdrive[video]'` (or write a .gif instead)"
        )
    return path


def _checked(frames: Iterable, first_shape: list):
    """Yield frames as (H, W, 3) uint8 arrays of one shape; raise ValueError otherwise."""
    for i, frame in enumerate(frames):
        a = np.asarray(frame)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[-1] != 3:
            raise ValueError(
                f"frames[{i}]: expected an (H, W, 3) uint8 array, got shape {a.shape} "
                f"dtype {a.dtype}"
            )
        if not first_shape:
            first_shape.append(a.shape)
        elif a.shape != first_shape[0]:
            raise ValueError(
                f"frames[{i}]: shape {a.shape} differs from the first frame's {first_shape[0]}"
            )
        yield a


def write_video(frames: Iterable, path, fps: float = 10, colours=None) -> Path:
    """Write `frames` (an iterable of (H, W, 3) uint8 arrays, streamed) to `path`.

    The extension picks the format: .gif (Pillow; identical consecutive frames are merged
    by Pillow into one longer frame) or .mp4 (H.264 via imageio-ffmpeg, the `video` extra).
    A GIF has one palette of 256 colours, taken from the first frame and `colours` ((K, 3)
    uint8 or RGB floats in [0, 1], those later frames may show first), every frame mapped
    onto it without dithering. Returns the path written.
    """
    path = check_video_path(path)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps={fps!r}: must be a finite number > 0")
    folder = path.parent
    if not folder.is_dir():
        raise FileNotFoundError(f"path={str(path)!r}: folder {str(folder)!r} does not exist")
    ext = path.suffix.lower()
    shape: list = []
    with atomic_path(path, suffix=ext) as tmp:
        if ext == ".gif":
            _write_gif(_checked(frames, shape), tmp, fps, colours)
        else:
            _write_mp4(_checked(frames, shape), tmp, fps)
        if not shape:
            raise ValueError("frames: no frames to write")
    return path


def gif_palette(first: np.ndarray, colours=None):
    """A Pillow palette image of 256 colours for frames like `first` ((H, W, 3) uint8):
    Pillow's median cut over the first frame with a strip of `colours` below it."""
    from PIL import Image

    img = first
    if colours is not None and len(colours):
        c = np.asarray(colours)
        c = np.round(255 * c).astype(np.uint8) if c.dtype.kind == "f" else c.astype(np.uint8)
        strip = np.resize(np.repeat(c[:, :3], 4, axis=0), (first.shape[1], 3))
        img = np.concatenate([first, np.broadcast_to(strip, (4, *strip.shape))], 0)
    return Image.fromarray(np.ascontiguousarray(img)).quantize(256)


def _write_gif(frames, tmp: str, fps: float, colours=None) -> None:
    # one palette for the clip: mapping a frame onto it costs ~0.5 ms, where Pillow's own
    # per-frame median cut cost ~16 ms (a third of a rendered GIF's time)
    from PIL import Image

    frames = iter(frames)
    first = next(frames, None)
    if first is None:
        return
    pal = gif_palette(first, colours)

    def mapped(frame):
        return Image.fromarray(frame).quantize(palette=pal, dither=Image.Dither.NONE)

    images = [mapped(first)] + [mapped(f) for f in frames]
    duration = 1000.0 / fps  # ms per frame (Pillow rounds to 10 ms)
    images[0].save(
        tmp, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0
    )


def _write_mp4(frames, tmp: str, fps: float) -> None:
    import imageio.v2 as iio2

    # macro_block_size=2: H.264 in yuv420p needs even sizes, not multiples of 16
    writer = iio2.get_writer(
        tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", macro_block_size=2
    )
    try:
        for frame in frames:
            writer.append_data(frame)
    finally:
        writer.close()
