"""Bird's-eye frames of one SimState: road, lanes, vehicles, the ego's safety bounds.

The camera follows the ego and turns with the road: the reference line's tangent at the
ego points right, the ego sits at 40 % of the frame width, the road is centred vertically.
Curves are drawn by sampling `road.to_global` over the visible arc length (one jitted call
per frame). Colours by `kind`: ego red, IDM blue, rule-based slow / normal / fast in
yellow / white / magenta. The ego's lateral bounds [d + dd_lo, d + dd_hi] are a yellow band
ahead of it, its speed bounds [v + dv_lo, v + dv_hi] a green interval on the speed bar.

Matplotlib's Agg canvas is used directly (no pyplot, no global backend switch); one figure
per frame size is cached and its artists are updated in place, so a frame costs one draw.
"""

from __future__ import annotations

import math
import threading

import jax
import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon, Rectangle

from optdrive import runtime
from optdrive.sim.road import advance_pose
from optdrive.sim.state import EGO, IDM, RULE_FAST, RULE_NORMAL, RULE_SLOW

__all__ = ["FRAME_COLOURS", "KIND_COLOURS", "render_frame"]

GRASS = (0.31, 0.45, 0.29)
ASPHALT = (0.33, 0.33, 0.35)
MARKING = (0.95, 0.95, 0.95)
KIND_COLOURS = {
    EGO: (0.90, 0.15, 0.15),
    IDM: (0.30, 0.55, 0.95),
    RULE_SLOW: (0.95, 0.80, 0.25),
    RULE_NORMAL: (0.88, 0.88, 0.88),
    RULE_FAST: (0.85, 0.40, 0.85),
}
_OTHER_COLOUR = (0.5, 0.5, 0.5)
BAR_GREEN, ALERT_RED = (0.2, 0.85, 0.3), (0.8, 0.0, 0.0)
FRAME_COLOURS = (
    GRASS,
    ASPHALT,
    MARKING,
    *KIND_COLOURS.values(),
    _OTHER_COLOUR,
    BAR_GREEN,
    ALERT_RED,
)
"""The flat colours a frame may show (a video's palette keeps them)."""

EGO_X_FRAC = 0.4
"""Horizontal position of the ego in the frame (fraction of the width from the left)."""
N_ROAD_SAMPLES = 256
"""Samples per lane line over the visible arc length."""
N_BAND_SAMPLES = 16
BAND_BEHIND, BAND_AHEAD = 4.0, 30.0
"""Extent (m) of the lateral-bounds band behind and ahead of the ego's centre."""
DASH_PERIOD, DASH_LENGTH = 12.0, 4.0
"""Inner lane markings: a DASH_LENGTH m dash every DASH_PERIOD m of arc length."""


# ---- geometry (NumPy around one jitted to_global) -------------------------------------------
@runtime.cache(maxsize=32)
def _to_global_fn(road):
    """Jitted road.to_global for one Road (Roads are cached per preset, hashed by identity)."""
    return jax.jit(road.to_global)


@runtime.cache(maxsize=32)
def _closure(road) -> np.ndarray:
    """Global displacement (2,) from s = 0 to s = length (0 on a closed circuit).

    The 'straight' preset is a loop in s but not in the plane; adding this per lap keeps
    the picture continuous where the visible range wraps.
    """
    x, y, _ = advance_pose(
        float(road.seg_x[-1]),
        float(road.seg_y[-1]),
        float(road.seg_heading[-1]),
        float(road.seg_length[-1]),
        float(road.seg_kappa[-1]),
    )
    return np.array([x - float(road.seg_x[0]), y - float(road.seg_y[0])])


def _host_state(state) -> dict:
    """The fields of one SimState the renderer needs, as NumPy arrays."""
    names = ("s", "d", "gamma", "v", "length", "width", "valid", "kind", "t", "bounds")
    names = (*names, "ego_collided")
    vals = jax.device_get(tuple(getattr(state, n) for n in names))
    out = {n: np.asarray(v) for n, v in zip(names, vals, strict=True)}
    if out["s"].ndim != 1:
        raise ValueError(
            f"state: render_frame draws one environment, got per-vehicle arrays of shape "
            f"{out['s'].shape} (index a batch first)"
        )
    return out


def _geometry(road, st: dict, x_behind: float, x_ahead: float):
    """View-frame coordinates of the lane lines, the vehicles and the bounds band."""
    L, W, nl = road.length, road.width, road.n_lanes
    s_e, d_e = float(st["s"][0]), float(st["d"][0])
    margin = 1.2
    lo, hi = -(x_behind * margin + 10.0), x_ahead * margin + 10.0
    if hi - lo >= L:
        lo, hi = -0.5 * L, 0.5 * L
    m = N_ROAD_SAMPLES
    rel_line = np.linspace(lo, hi, m)
    d_lines = np.arange(nl + 1) * road.lane_width  # right edge, lane lines, left edge
    rel_veh = (st["s"] - s_e + 0.5 * L) % L - 0.5 * L
    dd_lo, dd_hi = float(st["bounds"][2]), float(st["bounds"][3])
    rel_band = np.linspace(-BAND_BEHIND, BAND_AHEAD, N_BAND_SAMPLES)
    rel = np.concatenate(
        [[0.0], np.tile(rel_line, nl + 1), rel_veh, rel_band, rel_band]
    )  # (1 + (nl+1) m + N + 2B,)
    d = np.concatenate(
        [
            [0.5 * W],
            np.repeat(d_lines, m),
            st["d"],
            np.full(N_BAND_SAMPLES, d_e + dd_lo),
            np.full(N_BAND_SAMPLES, d_e + dd_hi),
        ]
    )
    s_unwrapped = s_e + rel
    laps = np.floor(s_unwrapped / L)
    s = np.clip(s_unwrapped - laps * L, 0.0, L - 1e-3)
    x, y, th = (np.asarray(a, np.float64) for a in _to_global_fn(road)(s, d))
    closure = _closure(road)
    x, y = x + laps * closure[0], y + laps * closure[1]
    # view frame: origin at the reference line at the ego, x along its tangent
    c, sn = math.cos(th[0]), math.sin(th[0])
    dx, dy = x - x[0], y - y[0]
    vx, vy = c * dx + sn * dy, -sn * dx + c * dy
    th = th - th[0]
    i = 1
    lines = np.stack([vx[i : i + (nl + 1) * m], vy[i : i + (nl + 1) * m]], -1).reshape(nl + 1, m, 2)
    i += (nl + 1) * m
    n = st["s"].shape[0]
    veh = (vx[i : i + n], vy[i : i + n], th[i : i + n])
    i += n
    b = N_BAND_SAMPLES
    band = np.stack([vx[i : i + 2 * b], vy[i : i + 2 * b]], -1).reshape(2, b, 2)
    return s_e + rel_line, lines, veh, band


def _boxes(x, y, heading, length, width) -> np.ndarray:
    """Corners (K, 4, 2) of rectangles centred at (x, y), rotated by `heading` (rad)."""
    hl, hw = 0.5 * length, 0.5 * width
    local = np.stack(
        [
            np.stack([hl, hw], -1),
            np.stack([-hl, hw], -1),
            np.stack([-hl, -hw], -1),
            np.stack([hl, -hw], -1),
        ],
        1,
    )  # (K, 4, 2)
    c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
    gx = x[:, None] + c * local[..., 0] - s * local[..., 1]
    gy = y[:, None] + s * local[..., 0] + c * local[..., 1]
    return np.stack([gx, gy], -1)


# ---- the cached canvas ----------------------------------------------------------------------
class _Canvas:
    """One Agg figure of a fixed pixel size with every artist created once."""

    def __init__(self, size: tuple[int, int]):
        w_px, h_px = size
        dpi = 100.0
        self.size = size
        self.fig = Figure(figsize=(w_px / dpi, h_px / dpi), dpi=dpi, facecolor=GRASS)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        self.ax = ax
        self.road = Polygon(np.zeros((3, 2)), closed=True, fc=ASPHALT, ec="none", zorder=1)
        ax.add_patch(self.road)
        self.edges = LineCollection([], colors=[MARKING], linewidths=1.6, zorder=2)
        self.dashes = LineCollection([], colors=[MARKING], linewidths=1.2, zorder=2)
        ax.add_collection(self.edges)
        ax.add_collection(self.dashes)
        self.band = Polygon(
            np.zeros((3, 2)),
            closed=True,
            fc=(1.0, 0.85, 0.1, 0.28),
            ec=(1.0, 0.85, 0.1, 0.9),
            lw=1.0,
            zorder=3,
        )
        ax.add_patch(self.band)
        self.vehicles = PolyCollection([], edgecolors="black", linewidths=0.6, zorder=4)
        ax.add_collection(self.vehicles)
        self.ego = Polygon(
            np.zeros((3, 2)), closed=True, fc=KIND_COLOURS[EGO], ec="white", lw=1.4, zorder=5
        )
        ax.add_patch(self.ego)
        box = {"boxstyle": "round,pad=0.3", "fc": (0, 0, 0, 0.55), "ec": "none"}
        self.text = ax.text(
            0.01,
            0.97,
            "",
            transform=ax.transAxes,
            va="top",
            ha="left",
            color="white",
            family="monospace",
            fontsize=8,
            zorder=10,
            bbox=box,
        )
        self.alert = ax.text(
            0.5,
            0.5,
            "",
            transform=ax.transAxes,
            va="center",
            ha="center",
            color="white",
            fontsize=16,
            weight="bold",
            zorder=11,
            bbox={"boxstyle": "round,pad=0.4", "fc": (*ALERT_RED, 0.8), "ec": "none"},
        )
        # speed bar (axes coordinates): 0 .. v_max, allowed interval, speed, limit
        x0, y0, bw, bh = 0.58, 0.04, 0.40, 0.035
        self.bar = (x0, bw)
        tr = ax.transAxes
        ax.add_patch(
            Rectangle(
                (x0, y0), bw, bh, transform=tr, fc=(0, 0, 0, 0.55), ec="white", lw=0.8, zorder=10
            )
        )
        self.bar_ok = Rectangle(
            (x0, y0), 0.0, bh, transform=tr, fc=(*BAR_GREEN, 0.85), ec="none", zorder=11
        )
        ax.add_patch(self.bar_ok)
        self.bar_v = Line2D(
            [x0, x0], [y0 - 0.01, y0 + bh + 0.01], transform=tr, color="white", lw=2.0, zorder=12
        )
        self.bar_lim = Line2D(
            [x0, x0],
            [y0, y0 + bh],
            transform=tr,
            color=(1, 0.3, 0.3),
            lw=1.2,
            ls=(0, (2, 1)),
            zorder=12,
        )
        ax.add_line(self.bar_v)
        ax.add_line(self.bar_lim)
        self.bar_text = ax.text(
            x0 + bw,
            y0 + bh + 0.015,
            "",
            transform=tr,
            va="bottom",
            ha="right",
            color="white",
            family="monospace",
            fontsize=7,
            zorder=12,
            bbox={"boxstyle": "round,pad=0.2", "fc": (0, 0, 0, 0.45), "ec": "none"},
        )

    def draw(self) -> np.ndarray:
        # unhinted glyphs: a third faster to rasterise (text is most of a frame's cost)
        with matplotlib.rc_context({"text.hinting": "none"}):
            self.canvas.draw()
        buf = np.asarray(self.canvas.buffer_rgba())
        return np.ascontiguousarray(buf[..., :3])


_LOCK = threading.Lock()


@runtime.cache(maxsize=None)
def _canvas_of(size: tuple[int, int]) -> _Canvas:
    """The one canvas of each frame size (pixels)."""
    return _Canvas(size)


def _canvas(size) -> _Canvas:
    size = (int(size[0]), int(size[1]))
    if size[0] < 16 or size[1] < 16:
        raise ValueError(f"size={size}: a frame must be at least 16 x 16 pixels (width, height)")
    return _canvas_of(size)


# ---- public ---------------------------------------------------------------------------------
def render_frame(
    env,
    state,
    params=None,
    width_m: float = 120.0,
    size: tuple[int, int] = (640, 320),
    info: dict | None = None,
) -> np.ndarray:
    """Bird's-eye RGB frame (H, W, 3) uint8 of one SimState, following the ego.

    Args:
        env: the optdrive Env (its road and config are used).
        state: one SimState (per-vehicle arrays (N,)), device or NumPy arrays.
        params: EnvParams (speed limit and v_max for the speed bar); env's defaults if None.
        width_m: metres of road across the frame width; the height follows the aspect.
        size: (width, height) in pixels.
        info: optional overlay: "reward" (float) and "text" (str, an extra line).
    """
    if not width_m > 0:
        raise ValueError(f"width_m={width_m!r}: must be > 0")
    params = env.default_params if params is None else params
    road, cfg = env.road, env.config
    st = _host_state(state)
    with _LOCK:
        cv = _canvas(size)
        w_px, h_px = cv.size
        height_m = width_m * h_px / w_px
        x_behind, x_ahead = EGO_X_FRAC * width_m, (1.0 - EGO_X_FRAC) * width_m
        cv.ax.set_xlim(-x_behind, x_ahead)
        cv.ax.set_ylim(-0.5 * height_m, 0.5 * height_m)

        s_line, lines, (vx, vy, vth), band = _geometry(road, st, x_behind, x_ahead)
        cv.road.set_xy(np.concatenate([lines[0], lines[-1][::-1]]))
        cv.edges.set_segments([lines[0], lines[-1]])
        seg_mid = 0.5 * (s_line[1:] + s_line[:-1])
        on = (seg_mid % DASH_PERIOD) < DASH_LENGTH
        pieces = [np.stack([ln[:-1][on], ln[1:][on]], 1) for ln in lines[1:-1]]
        cv.dashes.set_segments(np.concatenate(pieces) if pieces else [])
        cv.band.set_xy(np.concatenate([band[0], band[1][::-1]]))

        heading = vth + st["gamma"]
        boxes = _boxes(vx, vy, heading, st["length"], st["width"])
        r = math.hypot(x_ahead, 0.5 * height_m) + 10.0
        show = st["valid"] & (np.arange(len(vx)) != 0) & (np.hypot(vx, vy) < r)
        cv.vehicles.set_verts(list(boxes[show]))
        cv.vehicles.set_facecolors(
            [KIND_COLOURS.get(int(k), _OTHER_COLOUR) for k in st["kind"][show]]
        )
        cv.ego.set_xy(boxes[0])

        v, d = float(st["v"][0]), float(st["d"][0])
        dv_lo, dv_hi, dd_lo, dd_hi = (float(b) for b in st["bounds"])
        t = int(st["t"])
        lane = int(np.clip(math.floor(d / road.lane_width), 0, road.n_lanes - 1))
        lines_txt = [
            f"t {t * cfg.dt:7.1f} s  step {t}",
            f"v {v:5.1f} m/s ({v * 3.6:5.1f} km/h)  lane {lane}",
            f"\u0394v [{dv_lo:+6.1f}, {dv_hi:+6.1f}] m/s",
            f"\u0394d [{dd_lo:+6.2f}, {dd_hi:+6.2f}] m",
        ]
        info = info or {}
        if info.get("reward") is not None:
            lines_txt.append(f"reward {float(info['reward']):+.3f}")
        if info.get("text"):
            lines_txt.append(str(info["text"]))
        cv.text.set_text("\n".join(lines_txt))
        collided = bool(st["ego_collided"])
        cv.alert.set_text("COLLISION" if collided else "")
        cv.alert.set_visible(collided)

        v_max = max(float(np.asarray(params.v_max)), 1e-6)
        x0, bw = cv.bar

        def bar_x(speed):
            return x0 + bw * float(np.clip(speed / v_max, 0.0, 1.0))

        lo_x, hi_x = bar_x(v + dv_lo), bar_x(v + dv_hi)
        cv.bar_ok.set_x(lo_x)
        cv.bar_ok.set_width(max(hi_x - lo_x, 0.002))
        cv.bar_v.set_xdata([bar_x(v), bar_x(v)])
        lim = float(np.asarray(params.speed_limit))
        cv.bar_lim.set_xdata([bar_x(lim), bar_x(lim)])
        cv.bar_text.set_text(f"speed {v:4.1f} in [{v + dv_lo:4.1f}, {v + dv_hi:4.1f}] m/s")
        return cv.draw()
