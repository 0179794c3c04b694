"""A deployable policy in one file: what `steady-actor --policy FILE --deterministic` runs with numpy
alone (no learner, no network, no torch), and what `steady export --format onnx` converts.

The learner writes one at each checkpoint and at the end of the run, from the weights it last
published (`RUN_DIR/checkpoint/policies/v{version}.steady`); the api serves them
(`GET /api/v1/runs/{id}/policy?version=V`) and `steady export RUN` downloads one.

Format: a msgpack map (`FORMAT`, `FORMAT_VERSION`), with the run's `algorithm`, the observation and
action spaces' bounds as lists of floats (infinities as msgpack floats), and `weights`, the
`PolicyWeights` message exactly as the learner published it (encoded by `steady_shared.protocol.codec`,
checked again when read). Reading refuses anything else, naming what is wrong.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

from steady_shared.params.run import ALGORITHMS
from steady_shared.protocol.codec import ProtocolError, decode, encode
from steady_shared.protocol.messages import BoxSpace, PolicyWeights

FORMAT = "steady-policy"
FORMAT_VERSION = 1
SUFFIX = ".steady"
MAX_FILE_BYTES = 256 * 1024 * 1024


class PolicyFileError(ValueError):
    """A policy file that cannot be used; the message says why."""


@dataclass(frozen=True)
class PolicyFile:
    algorithm: str
    observation_space: BoxSpace
    action_space: BoxSpace
    weights: PolicyWeights

    def dumps(self) -> bytes:
        return msgpack.packb(
            {
                "format": FORMAT,
                "format_version": FORMAT_VERSION,
                "algorithm": self.algorithm,
                "observation_low": self.observation_space.low.astype(float).tolist(),
                "observation_high": self.observation_space.high.astype(float).tolist(),
                "action_low": self.action_space.low.astype(float).tolist(),
                "action_high": self.action_space.high.astype(float).tolist(),
                "weights": encode(self.weights),
            },
            use_bin_type=True,
        )

    def write(self, path: Path) -> Path:
        """Write atomically (a temporary name, then renamed into place); returns `path`."""
        path.parent.mkdir(parents=True, exist_ok=True)
        part = path.with_name(path.name + ".part")
        part.write_bytes(self.dumps())
        os.replace(part, path)
        return path

    @classmethod
    def loads(cls, data: bytes) -> PolicyFile:
        try:
            raw = msgpack.unpackb(data, raw=False, strict_map_key=True)
        except (ValueError, msgpack.UnpackException) as error:
            raise PolicyFileError(f"not a Steady policy file: {error}") from None
        if not isinstance(raw, dict) or raw.get("format") != FORMAT:
            raise PolicyFileError(f"not a Steady policy file (no format {FORMAT!r})")
        if raw.get("format_version") != FORMAT_VERSION:
            raise PolicyFileError(
                f"policy file format version {raw.get('format_version')!r}; "
                f"this Steady reads {FORMAT_VERSION}"
            )
        algorithm = raw.get("algorithm")
        if algorithm not in ALGORITHMS:
            raise PolicyFileError(f"unknown algorithm {algorithm!r} (known: {', '.join(ALGORITHMS)})")
        spaces = {role: _space(raw, role) for role in ("observation", "action")}
        weights = raw.get("weights")
        if not isinstance(weights, bytes):
            raise PolicyFileError("the policy file holds no weights")
        try:
            message = decode(weights, max_bytes=MAX_FILE_BYTES, expect=PolicyWeights)
        except ProtocolError as error:
            raise PolicyFileError(f"the policy file's weights are not valid: {error}") from None
        return cls(algorithm, spaces["observation"], spaces["action"], message)

    @classmethod
    def read(cls, path: Path) -> PolicyFile:
        try:
            size = path.stat().st_size
            if size > MAX_FILE_BYTES:
                raise PolicyFileError(f"{path} is {size} bytes, more than {MAX_FILE_BYTES}")
            return cls.loads(path.read_bytes())
        except OSError as error:
            raise PolicyFileError(f"cannot read the policy file {path}: {error}") from None


def _space(raw: dict[str, Any], role: str) -> BoxSpace:
    low, high = raw.get(f"{role}_low"), raw.get(f"{role}_high")
    if not isinstance(low, list) or not isinstance(high, list) or not low or len(low) != len(high):
        raise PolicyFileError(f"the policy file's {role} bounds are not two lists of the same length")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in [*low, *high]):
        raise PolicyFileError(f"the policy file's {role} bounds are not numbers")
    try:
        return BoxSpace.of(np.array(low, np.float64), np.array(high, np.float64))
    except ValueError as error:
        raise PolicyFileError(f"the policy file's {role} space: {error}") from None
