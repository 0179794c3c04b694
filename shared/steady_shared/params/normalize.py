"""The Zoo's ``normalize`` hyperparameter (torch-free): whether, and how, observations and rewards are
normalized with running statistics as SB3's ``VecNormalize`` does. Used by SAC, PPO and A2C alike.

Accepted forms, as the RL Zoo writes them: ``true`` / ``false`` (or ``null``), a mapping, or its string
(``"dict(norm_obs=True, norm_reward=False)"``, ``"{'norm_obs': False, 'norm_reward': True}"``) with
the ``VecNormalize`` keywords ``norm_obs``, ``norm_reward``, ``clip_obs``, ``clip_reward``, ``gamma``
and ``epsilon``. As in the Zoo, the entry's own ``gamma`` (when given) replaces the one here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any

from steady_shared.params.zoo_values import boolean, mapping_from_text, real

__all__ = ["NORMALIZE_KEYS", "NormalizeSpec", "normalize", "normalize_spec"]

_PARSERS = {
    "norm_obs": boolean,
    "norm_reward": boolean,
    "clip_obs": real(0.0, 1e6, low_open=True),
    "clip_reward": real(0.0, 1e6, low_open=True),
    "gamma": real(0.0, 1.0),
    "epsilon": real(0.0, 1.0, low_open=True),
}
NORMALIZE_KEYS = tuple(_PARSERS)
"""The VecNormalize keywords a ``normalize`` mapping may set."""

VECNORMALIZE_FILE = "vecnormalize.pkl"
"""SB3's pickled ``VecNormalize`` that a ``normalize`` run's checkpoint folder holds beside
``model.zip``, under the name RL Zoo gives it (its ``enjoy`` and ``VecNormalize.load`` read it)."""

_REFUSED = {
    "training": "statistics are always updated during training and frozen for evaluation",
    "norm_obs_keys": "observations are flat vectors (no dict observations)",
}


@dataclass(frozen=True)
class NormalizeSpec:
    """VecNormalize's settings for a run (defaults are VecNormalize's)."""

    norm_obs: bool = True
    norm_reward: bool = True
    clip_obs: float = 10.0
    clip_reward: float = 10.0
    gamma: float = 0.99
    epsilon: float = 1e-8

    def to_dict(self) -> dict[str, Any]:
        """The mapping form, which :func:`normalize` reads back unchanged."""
        return asdict(self)


def normalize(value: Any) -> dict[str, Any] | bool:
    """The typed ``normalize`` value: False, or the mapping with every NORMALIZE_KEYS key (plain values,
    so that a parsed run spec stays JSON). ValueError naming what was wrong."""
    if value is False or value is None:  # None: the stored form of a run without normalization
        return False
    if value is True:
        return NormalizeSpec().to_dict()
    if isinstance(value, str):
        value = mapping_from_text(value)
    if not isinstance(value, Mapping):
        raise ValueError(f"expected true, false, a mapping or dict(...), got {value!r}")
    typed: dict[str, Any] = {}
    for key, raw in value.items():
        name = str(key)
        if name in _REFUSED:
            raise ValueError(f"{name} cannot be set: {_REFUSED[name]}")
        if name not in _PARSERS:
            raise ValueError(f"unsupported key {name}; supported: {', '.join(NORMALIZE_KEYS)}")
        try:
            typed[name] = _PARSERS[name](raw)
        except ValueError as error:
            raise ValueError(f"{name}: {error}") from None
    return NormalizeSpec(**typed).to_dict()


def normalize_spec(typed: dict[str, Any] | bool, gamma: float | None) -> NormalizeSpec | None:
    """The spec of a typed ``normalize`` value (None when off); `gamma`, the entry's own discount
    when it sets one, replaces the mapping's (the Zoo's rule)."""
    if typed is False:
        return None
    spec = NormalizeSpec(**typed) if isinstance(typed, Mapping) else NormalizeSpec()
    return spec if gamma is None else replace(spec, gamma=gamma)
