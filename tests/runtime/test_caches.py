"""runtime.clear_caches() empties the module-level caches of sim/road.py and viz/render.py
(each is a runtime.cache: one left out of the registry keeps its entries here)."""

from optdrive import runtime
from optdrive.sim import road
from optdrive.sim.config import SimConfig
from optdrive.viz import render


def test_clear_caches_empties_the_road_and_render_caches():
    config = SimConfig(road="straight")
    r = road.make_road(config)
    render._to_global_fn(r)  # a jax.jit wrapper: nothing is compiled
    render._closure(r)
    render._canvas((16, 16))
    caches = {
        "sim.road._road_cached": road._road_cached,
        "viz.render._to_global_fn": render._to_global_fn,
        "viz.render._closure": render._closure,
        "viz.render._canvas_of": render._canvas_of,
    }
    assert all(c.cache_info().currsize > 0 for c in caches.values())
    runtime.clear_caches()
    assert {k: c.cache_info().currsize for k, c in caches.items()} == dict.fromkeys(caches, 0)
    assert road.make_road(config) is not r  # built again
