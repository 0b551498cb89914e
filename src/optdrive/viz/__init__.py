"""Visualisation: bird's-eye frames of a state, videos of rollouts, the report's plots."""

from optdrive.viz.episode import render_rollout
from optdrive.viz.render import render_frame
from optdrive.viz.video import write_video

__all__ = ["render_frame", "render_rollout", "write_video"]
