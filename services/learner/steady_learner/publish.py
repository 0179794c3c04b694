"""Shipping weights to actors: stamp a monotonically increasing version on the arrays and config the
algorithm exported, encode and publish."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from steady_shared.protocol.codec import encode
from steady_shared.protocol.messages import PolicyWeights


class WeightsPublisher:
    """Publishes PolicyWeights with versions counting up from the last one ever published in the run."""

    def __init__(self, run_id: str, publisher: Any, *, last_version: int = -1) -> None:
        self.run_id = run_id
        self._publisher = publisher
        self.version = last_version
        self.latest: bytes | None = None
        """The newest encoded weights, answered to actors that ask (late joiners)."""

    def publish(
        self,
        arrays: Mapping[str, np.ndarray],
        config: Mapping[str, Any],
        *,
        num_timesteps: int,
        n_updates: int,
    ) -> int:
        """Encode and publish one set of weights; return its new version."""
        self.version += 1
        message = PolicyWeights(
            run_id=self.run_id,
            version=self.version,
            num_timesteps=num_timesteps,
            n_updates=n_updates,
            arrays=dict(arrays),
            config=dict(config),
        )
        self.latest = encode(message)
        self._publisher.put(self.latest)
        return self.version
