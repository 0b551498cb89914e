"""Closed road circuits made of straight and circular-arc segments.

Road frame: `s` (m) runs along the reference line (the road's centre line), `d` (m) is the
lateral offset from the right road edge, so the reference line lies at d = W / 2 and
d' = d - W / 2. Curvature kappa > 0 turns left. Lane 0 is the rightmost.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from optdrive import runtime

# name -> list of (length (m), curvature (1/m)) segments, driven counter-clockwise
ROAD_PRESETS: dict[str, list[tuple[float, float]]] = {
    # default stadium: two 250 m straights, two half circles of R = 150 m (1442 m)
    "circuit": [(250.0, 0.0), (math.pi * 150.0, 1 / 150.0)] * 2,
    # hwsim's CIRCUIT: two 398 m straights, two half circles of R = 100 m
    "hwsim": [(398.0, 0.0), (math.pi * 100.0, 1 / 100.0)] * 2,
    # a long straight loop: a 2 km straight whose ends are joined (a ring without curvature)
    "straight": [(2000.0, 0.0)],
}


@dataclasses.dataclass(frozen=True, eq=False)
class Road:
    """Static road geometry; arrays are NumPy constants folded into jitted code."""

    seg_start: np.ndarray  # (K,) arc length where each segment starts (m)
    seg_length: np.ndarray  # (K,) (m)
    seg_kappa: np.ndarray  # (K,) curvature (1/m)
    seg_x: np.ndarray  # (K,) global start position of the reference line (m)
    seg_y: np.ndarray  # (K,)
    seg_heading: np.ndarray  # (K,) global heading at the segment start (rad)
    length: float  # total length (m)
    width: float  # road width W (m)
    lane_width: float
    n_lanes: int

    def curvature(self, s):
        """Curvature of the reference line at `s` (...,) in [0, length): (...,) 1/m.

        A sum of steps instead of a segment search: K is tiny and this vectorises.
        """
        s = jnp.asarray(s)
        dk = np.diff(self.seg_kappa, prepend=0.0)
        out = jnp.zeros_like(s) + self.seg_kappa[0]
        for k in range(1, len(dk)):  # K static segments, unrolled
            out = out + dk[k] * (s >= self.seg_start[k])
        return out

    def lane_center(self, lane):
        """Lateral offset d (m) of the centre of `lane` (...,) int."""
        return (jnp.asarray(lane) + 0.5) * self.lane_width

    def lane_of(self, d):
        """Lane index (...,) int32 that contains offset `d`, clipped to the road."""
        lane = jnp.floor(jnp.asarray(d) / self.lane_width).astype(jnp.int32)
        return jnp.clip(lane, 0, self.n_lanes - 1)

    def wrap(self, s):
        """Wrap `s` into [0, length) assuming |s| moved by less than one lap (no float mod)."""
        s = jnp.where(s >= self.length, s - self.length, s)
        return jnp.where(s < 0.0, s + self.length, s)

    def delta_s(self, s_from, s_to):
        """Signed shortest arc length from `s_from` to `s_to` on the loop: (-L/2, L/2]."""
        ds = s_to - s_from
        half = 0.5 * self.length
        ds = jnp.where(ds > half, ds - self.length, ds)
        return jnp.where(ds <= -half, ds + self.length, ds)

    def to_global(self, s, d):
        """Road frame (s, d) (...,) -> global (x, y, heading of the reference line) (...,)."""
        s = jnp.asarray(s, dtype=jnp.float32)
        dprime = jnp.asarray(d, dtype=jnp.float32) - 0.5 * self.width
        x = jnp.zeros_like(s)
        y = jnp.zeros_like(s)
        th = jnp.zeros_like(s)
        for k in range(len(self.seg_start)):
            u = s - self.seg_start[k]
            inside = (u >= 0) & (u < self.seg_length[k] + 1e-6)
            th0, kap = self.seg_heading[k], self.seg_kappa[k]
            thk = th0 + kap * u
            if kap == 0.0:
                xr = self.seg_x[k] + u * np.cos(th0)
                yr = self.seg_y[k] + u * np.sin(th0)
            else:
                cx = self.seg_x[k] - np.sin(th0) / kap
                cy = self.seg_y[k] + np.cos(th0) / kap
                xr = cx + jnp.sin(thk) / kap
                yr = cy - jnp.cos(thk) / kap
            x = jnp.where(inside, xr - dprime * jnp.sin(thk), x)
            y = jnp.where(inside, yr + dprime * jnp.cos(thk), y)
            th = jnp.where(inside, thk, th)
        return x, y, th


def advance_pose(x: float, y: float, th: float, length: float, kappa: float):
    """Pose (x, y, heading) after driving `length` (m) at curvature `kappa` (1/m) from a pose."""
    if kappa == 0.0:
        return x + length * math.cos(th), y + length * math.sin(th), th
    th1 = th + kappa * length
    x += (math.sin(th1) - math.sin(th)) / kappa
    y += (math.cos(th) - math.cos(th1)) / kappa
    return x, y, th1


def build_road(segments, n_lanes: int, lane_width: float) -> Road:
    """Chain `segments` [(length, curvature), ...] into a Road, integrating the start poses."""
    lengths = np.array([seg[0] for seg in segments], dtype=np.float64)
    kappas = np.array([seg[1] for seg in segments], dtype=np.float64)
    if np.any(lengths <= 0):
        raise ValueError(f"segments: every length must be > 0, got {lengths.tolist()}")
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    xs, ys, ths = [0.0], [0.0], [0.0]
    for length, kap in zip(lengths[:-1], kappas[:-1], strict=True):
        x, y, th = advance_pose(xs[-1], ys[-1], ths[-1], length, kap)
        xs.append(x)
        ys.append(y)
        ths.append(th)
    f32 = np.float32
    return Road(
        seg_start=starts.astype(f32),
        seg_length=lengths.astype(f32),
        seg_kappa=kappas.astype(f32),
        seg_x=np.array(xs, f32),
        seg_y=np.array(ys, f32),
        seg_heading=np.array(ths, f32),
        length=float(lengths.sum()),
        width=n_lanes * lane_width,
        lane_width=lane_width,
        n_lanes=n_lanes,
    )


@runtime.cache(maxsize=None)
def _road_cached(name: str, n_lanes: int, lane_width: float) -> Road:
    return build_road(ROAD_PRESETS[name], n_lanes, lane_width)


def make_road(config) -> Road:
    """The Road of a SimConfig (cached per preset, lanes and lane width)."""
    return _road_cached(config.road, config.n_lanes, config.lane_width)
