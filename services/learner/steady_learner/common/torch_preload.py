"""What torch imports on the first model build, imported while the learner waits for its first actor.

torch imports `torch._dynamo` (its compiler stack: 1.2-1.5 s of one core on the project's 2-core
machine) the first time an optimizer is made, inside SB3's model constructor. A fresh learner builds
its model only once the first actor's hello fixes the run's spaces, and its main thread has nothing
to do until then (the inbox thread answers the hellos), so it imports it in that wait instead: the
build that follows no longer pays for it. Nothing changes when the spaces are known at the start (a
resumed run, `--spaces`): the build then imports it as before.
"""

from __future__ import annotations


def preload() -> None:
    """Import `torch._dynamo` (what `torch.optim.Optimizer` imports on first use) in the calling thread:
    the learner's main thread, the one that builds the model."""
    import torch._dynamo  # noqa: F401
