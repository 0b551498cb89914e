"""Visualisation: bird's-eye frames of a state, videos, rollouts under fixed ego policies."""

from optdrive.viz.render import render_frame
from optdrive.viz.rollout import episode_metrics, render_rollout, rollout
from optdrive.viz.video import write_video

__all__ = ["episode_metrics", "render_frame", "render_rollout", "rollout", "write_video"]
