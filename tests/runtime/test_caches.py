"""runtime.clear_caches() empties every module-level cache: those of sim/road.py,
viz/render.py and the Gymnasium adapters (each a runtime.cache or cache_by: one left out
of the registry keeps its entries here), and no module keeps a functools cache of its own."""

import re
from pathlib import Path

import optdrive
from optdrive import gym, gym_vector, runtime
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


def test_clear_caches_empties_the_gymnasium_adapters_compile_caches():
    env = gym.HighwayEnv()  # traces the step (eval_shape); compiles only a tiny flatten
    venv = gym_vector.HighwayVectorEnv(1)  # jit wrappers, compiled at the first reset
    caches = {
        "gym._pieces": gym._pieces,
        "gym._compiled_for": gym._compiled_for,
        "gym_vector._compiled": gym_vector._compiled,
    }
    assert all(c.cache_info().currsize > 0 for c in caches.values())
    assert gym.pieces(env.sim, env.mode) is gym.pieces(venv.sim, "continuous")  # one entry
    before = gym.pieces(env.sim, env.mode)
    runtime.clear_caches()
    assert {k: c.cache_info().currsize for k, c in caches.items()} == dict.fromkeys(caches, 0)
    assert gym.pieces(env.sim, env.mode) is not before


def test_no_module_keeps_a_cache_the_registry_does_not_know():
    src = Path(optdrive.__file__).parent
    own = re.compile(r"functools\.(lru_cache|cache)\b|^_[A-Z_]+: dict\[.*\] = \{\}", re.M)
    found = [
        str(p.relative_to(src))
        for p in src.rglob("*.py")
        if p.parent.name != "runtime" and own.search(p.read_text())
    ]
    assert found == []
