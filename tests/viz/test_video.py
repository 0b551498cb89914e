"""GIF palettes (no JAX: plain frames)."""

import imageio.v3 as iio
import numpy as np

from optdrive.viz.video import write_video

MAGENTA = (217, 102, 217)


def _frames():
    """A grey ramp, then the same ramp with a magenta block the first frame lacks."""
    ramp = np.repeat(np.linspace(40, 200, 64).astype(np.uint8)[None, :, None], 32, 0)
    first = np.repeat(ramp, 3, -1)
    later = first.copy()
    later[8:24, 16:48] = MAGENTA
    return first, later


def test_gif_frames_come_back_close_and_given_colours_are_kept(tmp_path):
    first, later = _frames()
    path = write_video([first, later], tmp_path / "a.gif", fps=5, colours=[MAGENTA])
    back = iio.imread(path, index=None)[..., :3].astype(int)
    assert back.shape == (2, 32, 64, 3)
    assert np.abs(back[0] - first).mean() < 3.0  # the palette is the first frame's
    block = back[1, 8:24, 16:48]
    assert np.abs(block - MAGENTA).max() <= 8, block[0, 0]
    # float colours in [0, 1] name the same colour
    path = write_video([first, later], tmp_path / "b.gif", colours=[np.divide(MAGENTA, 255)])
    assert np.abs(iio.imread(path, index=1)[8:24, 16:48, :3].astype(int) - MAGENTA).max() <= 8


def test_gif_without_the_colour_maps_it_to_the_first_frame_palette(tmp_path):
    """What `colours` is for: a colour first seen later falls onto the nearest grey."""
    first, later = _frames()
    back = iio.imread(write_video([first, later], tmp_path / "c.gif"), index=1)[..., :3]
    block = back[8:24, 16:48].astype(int)
    assert np.abs(block - MAGENTA).max() > 40
    assert np.ptp(block[0, 0]) < 8  # grey
