"""The JAX highway simulator: road, vehicles, traffic, safety bounds, reward, env."""

from optdrive.sim.config import EnvParams, SimConfig, validate_params
from optdrive.sim.env import Env, make
from optdrive.sim.state import SimState

__all__ = ["Env", "EnvParams", "SimConfig", "SimState", "make", "validate_params"]
