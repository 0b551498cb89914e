"""A video of one rollout: every `every`-th counted state of a Trajectory, real time.

traj = jax.jit(lambda k: rollout(he, IDMPolicy(env), k, 300, keep_states=True))(key)
render_rollout(env, traj, "idm.gif")
"""

from __future__ import annotations

import jax
import numpy as np

from optdrive.options.core import OPTION_NAMES, REASON_NAMES
from optdrive.viz.render import FRAME_COLOURS, render_frame
from optdrive.viz.video import check_video_path, write_video

__all__ = ["render_rollout"]


def _option_text(traj, i) -> str | None:
    """'option: vel_up / lane_left  (ended: target_reached)' for step i, if options ran."""
    lon, lat = int(traj.lon[i]), int(traj.lat[i])
    if lon < 0 and lat < 0:
        return None  # no options (the continuous interface)
    names = [OPTION_NAMES[o] if o >= 0 else "-" for o in (lon, lat)]
    text = names[0] if lon == lat else f"{names[0]} / {names[1]}"
    why = [REASON_NAMES[int(r)] for r in np.asarray(traj.reasons[i]) if r > 1]
    return f"option: {text}" + (f"  (ended: {', '.join(why)})" if why else "")


def render_rollout(
    env,
    traj,
    out_path,
    every: int = 1,
    *,
    params=None,
    fps: float | None = None,
    width_m: float = 120.0,
    size: tuple[int, int] = (640, 320),
):
    """Render every `every`-th counted state of one rollout (a Trajectory with leaves (T,)
    and its states: `rollout(..., keep_states=True)`) and write a GIF or MP4.

    fps defaults to real time, 1 / (dt * every). Frames are streamed to the writer.
    Returns the path written.
    """
    if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
        raise ValueError(f"every={every!r}: must be an int >= 1")
    if traj.states is None:
        raise ValueError("traj: has no states to render (roll out with keep_states=True)")
    if np.ndim(traj.alive) != 1:
        raise ValueError(f"traj: one rollout expected, leaves (T,), got {np.shape(traj.alive)}")
    out_path = check_video_path(out_path)  # fail before rendering
    params = env.default_params if params is None else params
    traj = jax.device_get(traj)
    idx = np.flatnonzero(np.asarray(traj.alive, bool))[::every]
    if idx.size == 0:
        raise ValueError("traj: the rollout has no counted steps to render")
    if fps is None:
        fps = 1.0 / (env.config.dt * every)

    def frames():
        for i in idx:
            state = jax.tree_util.tree_map(lambda a, i=i: a[i], traj.states)
            info = {"reward": float(traj.reward[i]), "text": _option_text(traj, i)}
            yield render_frame(env, state, params, width_m=width_m, size=size, info=info)

    return write_video(frames(), out_path, fps=fps, colours=FRAME_COLOURS)
