import pytest

from optdrive.agents.config import AgentConfig
from optdrive.train import TrainConfig


def tiny(setup="options", **kw) -> TrainConfig:
    """A configuration that compiles and runs in seconds (light traffic, short episodes)."""
    base = dict(
        setup=setup,
        seeds=2,
        episodes=3,
        episode_steps=40,
        warmup_steps=40,
        buffer_size=400,
        eval_every=1,
        eval_episodes=2,
        eval_steps=20,
        checkpoint_every=1,
        n_vehicles=20,
        density_min=2.0,
        density_max=3.0,
        agent=AgentConfig(batch_size=16),
    )
    return TrainConfig(**(base | kw))


@pytest.fixture
def tiny_config():
    return tiny
