import numpy as np
import pytest

from optdrive.sim import SimConfig
from optdrive.sim.road import ROAD_PRESETS, build_road, make_road


@pytest.mark.parametrize("name", sorted(ROAD_PRESETS))
def test_circuit_closes_and_is_continuous(name):
    road = make_road(SimConfig(road=name))
    if name == "straight":
        return  # a straight loop is closed by identification of its ends, not in the plane
    s = np.linspace(0.0, road.length - 1e-3, 4001)
    x, y, th = (np.asarray(a) for a in road.to_global(s, np.full_like(s, road.width / 2)))
    step = np.hypot(np.diff(x), np.diff(y))
    np.testing.assert_allclose(step, s[1] - s[0], rtol=1e-2)  # unit speed along s
    x0, y0, _ = road.to_global(np.array([0.0]), np.array([road.width / 2]))
    assert np.hypot(x[-1] - x0[0], y[-1] - y0[0]) < 0.05
    assert abs(th[-1] - th[0] - 2 * np.pi) < 1e-2


def test_hwsim_geometry_and_curvature():
    road = make_road(SimConfig(road="hwsim"))
    assert abs(road.length - (2 * 398 + 2 * np.pi * 100)) < 1e-3
    k = np.asarray(road.curvature(np.array([10.0, 398.0 + 5.0, 398 + np.pi * 100 + 5.0])))
    np.testing.assert_allclose(k, [0.0, 0.01, 0.0], atol=1e-7)


def test_wrap_and_delta_s():
    road = make_road(SimConfig())
    L = road.length
    assert float(road.wrap(L + 1.0)) == pytest.approx(1.0, abs=1e-3)
    assert float(road.wrap(-1.0)) == pytest.approx(L - 1.0, abs=1e-3)
    assert float(road.delta_s(L - 5.0, 5.0)) == pytest.approx(10.0, abs=1e-3)
    assert float(road.delta_s(5.0, L - 5.0)) == pytest.approx(-10.0, abs=1e-3)


def test_lanes():
    road = make_road(SimConfig())
    assert float(road.lane_center(0)) == pytest.approx(1.8)
    assert int(road.lane_of(5.0)) == 1 and int(road.lane_of(-1.0)) == 0
    assert int(road.lane_of(99.0)) == road.n_lanes - 1


def test_bad_segments():
    with pytest.raises(ValueError, match="length"):
        build_road([(0.0, 0.0)], 3, 3.6)
