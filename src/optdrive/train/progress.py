"""The progress bar of one training run: "compiling…" until the first episode ends, then
episodes done, the mean training return, seed-steps/s and the last evaluation score.

Used by `RunWriter` (the CLI's `optdrive train`) and by a bare `make_train(config)(key)` when
no callback is given, so neither sits silent through its 20-40 s of compilation.
"""

from __future__ import annotations

import sys

import numpy as np


class TrainProgress:
    """A tqdm bar over the episodes of one run (writes to `file`, stderr by default)."""

    def __init__(self, config, start_episode: int = 0, file=None):
        from tqdm import tqdm

        self.c = config
        self.bar = tqdm(
            total=config.episodes, initial=start_episode, unit="ep", desc=config.setup,
            file=file if file is not None else sys.stderr,
        )  # fmt: skip
        # the first evaluation and episode compile first: say so, not a bare 0 %
        self.bar.set_postfix_str("compiling…")
        self.last_eval: float | None = None
        # seed-steps/s over the episodes after this bar's first report: the first one
        # compiles (20-40 s), which would drag the rate down for the whole run
        self.start: int | None = None
        self.wall = 0.0

    def episode(self, metrics: dict, episodes_done: int, wall_s: float) -> None:
        """After an episode: metrics["return"] (R,); wall_s: that episode's wall-clock."""
        self.bar.update(episodes_done - self.bar.n)
        text = f"ret {np.mean(metrics['return']):.1f}"
        if self.start is None:
            self.start = episodes_done
        else:
            self.wall += wall_s
            steps = self.c.seeds * (episodes_done - self.start) * self.c.episode_steps
            if self.wall > 0:
                text += f", {steps / self.wall:,.0f} seed-steps/s"
        if self.last_eval is not None:
            text += f", eval {self.last_eval:.3f}"
        self.bar.set_postfix_str(text)

    def evaluation(self, reward_mean: float) -> None:
        """After an evaluation: the mean reward per step over seeds and episodes."""
        self.last_eval = float(reward_mean)

    def close(self) -> None:
        self.bar.close()
