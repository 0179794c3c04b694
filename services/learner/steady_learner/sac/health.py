"""A training-health signal: the critic's loss exploding (issue 18: poison inside the bounds drove
SAC's critic loss to 2.8e11 while the weights stayed finite, so nothing said anything).

`CriticLossWatch.observe(loss)` is given the critic loss SB3 logged for each training chunk. It keeps
an exponential moving average of the loss's log (over chunks, after `WARMUP_CHUNKS`); a chunk whose
loss is more than `EXPLOSION_FACTOR` times that average (and above 1) is an explosion: the learner
counts it (`health/critic_loss_explosions`, a counter of the run's status, which the api turns into a
`health` event) and logs it. An explosion does not move the average, so a loss that stays up is
counted every chunk; the training itself goes on (the guard handles non-finite values).
"""

from __future__ import annotations

import math

EXPLOSION_FACTOR = 1000.0
WARMUP_CHUNKS = 20
AVERAGE_WEIGHT = 0.05
"""Weight of each new chunk in the moving average of log(loss)."""
COUNTER = "health/critic_loss_explosions"


class CriticLossWatch:
    def __init__(self) -> None:
        self.chunks = 0
        self.mean_log: float | None = None
        self.explosions = 0

    @property
    def typical(self) -> float:
        """The loss the average says is usual (nan before the first chunk)."""
        return math.nan if self.mean_log is None else math.exp(self.mean_log)

    def observe(self, loss: float) -> bool:
        """True when this chunk's loss is an explosion."""
        if not (math.isfinite(loss) and loss > 0):
            return False  # non-finite: the guard's business; 0: nothing to average
        self.chunks += 1
        if (
            self.mean_log is not None
            and self.chunks > WARMUP_CHUNKS
            and loss > 1.0
            and math.log(loss) > self.mean_log + math.log(EXPLOSION_FACTOR)
        ):
            self.explosions += 1
            return True
        log_loss = math.log(loss)
        self.mean_log = (
            log_loss
            if self.mean_log is None
            else (1 - AVERAGE_WEIGHT) * self.mean_log + AVERAGE_WEIGHT * log_loss
        )
        return False
