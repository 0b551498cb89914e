"""Training: configuration, the compiled training loop, evaluation, runs on disk."""

from optdrive.train.config import TrainConfig
from optdrive.train.loop import Trainer, TrainState, make_train
from optdrive.train.policy import Run

__all__ = ["Run", "TrainConfig", "TrainState", "Trainer", "make_train"]
