"""Optional real-time scheduling for the control-loop thread: a SCHED_FIFO priority and a CPU pin.

On a robot computer shared with other work (a camera driver, a learner on the same box), the normal
scheduler can delay a control tick by tens of milliseconds. A SCHED_FIFO thread runs before every
normal thread, and pinning it keeps it off a busy core. Both apply to the calling thread only (Linux
schedules threads), so the actor calls `apply` from the control loop once its network threads exist:
those stay at normal priority. SCHED_FIFO needs root or CAP_SYS_NICE; Linux's real-time throttling
(by default 95% of each second) still leaves the rest of the system some CPU if a step ever spins.
"""

from __future__ import annotations

import os
from dataclasses import dataclass


class RealtimeError(RuntimeError):
    """The requested scheduling could not be applied; the message says why."""


@dataclass(frozen=True)
class RealtimeSettings:
    """How the control-loop thread is scheduled."""

    priority: int = 0
    """SCHED_FIFO priority 1..99 for the control loop; 0 keeps the normal scheduler."""
    cpu: int | None = None
    """Pin the control loop to this CPU; None leaves it where the OS puts it."""

    def __post_init__(self) -> None:
        if not 0 <= self.priority <= 99:
            raise ValueError(f"real-time priority must be 0 (off) or 1..99, got {self.priority}")
        if self.cpu is not None and self.cpu not in os.sched_getaffinity(0):
            allowed = ", ".join(map(str, sorted(os.sched_getaffinity(0))))
            raise ValueError(f"cpu {self.cpu} is not available to this process (available: {allowed})")

    def apply(self) -> None:
        """Apply to the calling thread; raise RealtimeError if the OS refuses."""
        try:
            if self.cpu is not None:
                os.sched_setaffinity(0, {self.cpu})
            if self.priority:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except PermissionError:
            raise RealtimeError(
                f"not allowed to use SCHED_FIFO priority {self.priority}: run as root, grant CAP_SYS_NICE, "
                "or raise the rtprio limit (ulimit -r)"
            ) from None
        except OSError as error:
            raise RealtimeError(f"could not apply real-time scheduling: {error}") from None
