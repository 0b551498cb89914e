"""sim.collisions: the turned rectangles' overlap against a polygon reference."""

import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from optdrive.sim.collisions import box_half_extents, boxes_overlap


def _corners(cs, cd, length, width, g):
    u, v = np.array([np.cos(g), np.sin(g)]), np.array([-np.sin(g), np.cos(g)])
    c = np.array([cs, cd])
    return [
        c + a * length / 2 * u + b * width / 2 * v for a, b in ((1, 1), (-1, 1), (-1, -1), (1, -1))
    ]


def _clip(poly, a, b):
    """The part of polygon `poly` left of the directed line a -> b (Sutherland-Hodgman)."""

    def side(p):
        return (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])

    out = []
    for p, q in zip(poly, poly[1:] + poly[:1], strict=True):
        sp, sq = side(p), side(q)
        if sp >= 0:
            out.append(p)
        if sp * sq < 0:
            out.append(p + (q - p) * sp / (sp - sq))
    return out


def _area(poly):
    if len(poly) < 3:
        return 0.0
    x, y = np.array(poly).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def reference_overlap(ds, dd, l1, w1, g1, l2, w2, g2) -> bool:
    """The rectangles' intersection (polygon clipping) has an area."""
    a, b = _corners(0, 0, l1, w1, g1), _corners(ds, dd, l2, w2, g2)
    for p, q in zip(b, b[1:] + b[:1], strict=True):
        a = _clip(a, p, q)
    return _area(a) > 1e-6


def _reach(length, width, h, ax):
    c, s = np.cos(h), np.sin(h)
    return 0.5 * (length * abs(c * ax[0] + s * ax[1]) + width * abs(c * ax[1] - s * ax[0]))


def _margin(ds, dd, l1, w1, g1, l2, w2, g2) -> float:
    """Smallest |gap - reach| over the separating axes: near 0 the two touch."""
    axes = [ax for g in (g1, g2) for ax in ((np.cos(g), np.sin(g)), (-np.sin(g), np.cos(g)))]
    return min(
        abs(abs(ds * ax[0] + dd * ax[1]) - _reach(l1, w1, g1, ax) - _reach(l2, w2, g2, ax))
        for ax in axes
    )


box = st.tuples(
    st.floats(3.0, 12.0), st.floats(1.5, 2.5), st.floats(-0.3, 0.3)
)  # length (m), width (m), heading (rad)


@settings(max_examples=300, deadline=None)
@given(box, box, st.floats(-15.0, 15.0), st.floats(-4.0, 4.0))
def test_overlap_matches_the_polygon_reference(b1, b2, ds, dd):
    args = (ds, dd, *b1, *b2)
    if _margin(*args) < 1e-3:
        return  # touching within float32 rounding: either answer is right
    assert bool(boxes_overlap(*[jnp.float32(x) for x in args])) == reference_overlap(*args)


@settings(max_examples=200, deadline=None)
@given(box, box, st.floats(-15.0, 15.0), st.floats(-4.0, 4.0))
def test_the_enclosing_road_aligned_boxes_overlap_wherever_the_rectangles_do(b1, b2, ds, dd):
    """The safety bounds keep the enclosing boxes apart; that must keep the rectangles apart."""
    (l1, w1, g1), (l2, w2, g2) = b1, b2
    lon1, lat1 = box_half_extents(l1, w1, g1)
    lon2, lat2 = box_half_extents(l2, w2, g2)
    if bool(boxes_overlap(ds, dd, l1, w1, g1, l2, w2, g2)):
        assert abs(ds) < float(lon1 + lon2) + 1e-5 and abs(dd) < float(lat1 + lat2) + 1e-5


def test_a_turned_lorry_beside_a_leader_in_the_next_lane_is_no_collision():
    """Found with lorries at 25 veh/km/lane: a 7.3 m x 2.3 m vehicle turned -0.056 rad
    towards the lane on its right, 6.3 m behind and 2.52 m to the right of a 5.7 m x 2.4 m
    leader: the enclosing boxes overlap, the rectangles are about 0.35 m apart."""
    args = (6.3, 2.52, 7.3, 2.3, -0.056, 5.7, 2.4, 0.0)
    lon1, lat1 = box_half_extents(7.3, 2.3, -0.056)
    lon2, lat2 = box_half_extents(5.7, 2.4, 0.0)
    assert 6.3 < float(lon1 + lon2) and 2.52 < float(lat1 + lat2)  # the boxes overlap
    assert not reference_overlap(*args)
    assert not bool(boxes_overlap(*args))
    assert bool(
        boxes_overlap(6.3, 2.0, 7.3, 2.3, -0.056, 5.7, 2.4, 0.0)
    )  # 0.52 m closer: they touch
