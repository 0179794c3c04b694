"""Shipping weights to actors: export the SB3 actor, stamp a monotonically increasing version, publish."""

from __future__ import annotations

from typing import Any

from stable_baselines3 import SAC
from steady_shared.codec import encode
from steady_shared.messages import PolicyWeights

from .export import export_actor


class WeightsPublisher:
    """Publishes PolicyWeights with versions counting up from the last one ever published in the run."""

    def __init__(self, run_id: str, publisher: Any, *, last_version: int = -1) -> None:
        self.run_id = run_id
        self._publisher = publisher
        self.version = last_version
        self.latest: bytes | None = None
        """The newest encoded weights, answered to actors that ask (late joiners)."""

    def publish(self, model: SAC) -> int:
        """Export, encode and publish the model's actor; return the new version."""
        arrays, config = export_actor(model)
        self.version += 1
        message = PolicyWeights(
            run_id=self.run_id,
            version=self.version,
            num_timesteps=int(model.num_timesteps),
            n_updates=int(model._n_updates),
            arrays=arrays,
            config=config.to_dict(),
        )
        self.latest = encode(message)
        self._publisher.put(self.latest)
        return self.version
