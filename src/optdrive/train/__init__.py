"""Training: configuration, the compiled training loop, evaluation, runs on disk."""

from optdrive.train.config import TrainConfig
from optdrive.train.loop import Trainer, TrainState, make_train
from optdrive.train.trained import TrainedRun

__all__ = ["TrainConfig", "TrainState", "TrainedRun", "Trainer", "make_train"]
