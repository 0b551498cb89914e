import pytest

from optdrive.experiments.config import budget_sweep
from optdrive.train import TrainConfig


def tiny(setup="options", **kw) -> TrainConfig:
    """A configuration that compiles and runs in seconds (light traffic, short episodes):
    the training protocol of the tiny reproduction budget."""
    return budget_sweep("tiny").train.replace(setup=setup, **kw)


@pytest.fixture
def tiny_config():
    return tiny
