"""Reading hyperparameters as the RL Zoo writes them: YAML files (one entry per env id, or a bare
mapping) and ``key=value`` overrides. Needs PyYAML (imported when used; the robot side never does).

The loader is PyYAML's safe loader, plus YAML 1.2's float form: ``1e6`` and ``-3e-4`` are numbers
here (plain PyYAML reads them as strings, which is why Zoo files write ``!!float 1e6``). The values
are then typed by :func:`steady_shared.params.sac.parse_hyperparams`.
"""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path
from typing import Any

from steady_shared.params.sac import HyperparamError

_FLOAT_1_2 = re.compile(r"^[-+]?([0-9][0-9_]*\.?[0-9_]*|\.[0-9_]+)[eE][-+]?[0-9]+$")


@cache
def _loader() -> Any:
    import yaml

    class ZooLoader(yaml.SafeLoader):
        """Safe loading with YAML 1.2 floats (``1e6``)."""

    ZooLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_1_2, list("-+0123456789."))
    return ZooLoader


def load_yaml(text: str, *, source: str = "YAML") -> Any:
    """`text` parsed safely (no Python objects), with ``1e6`` read as a float."""
    import yaml

    try:
        return yaml.load(text, Loader=_loader())  # a SafeLoader subclass
    except yaml.YAMLError as error:
        raise HyperparamError(source, f"not valid YAML: {error}") from None


def parse_override(text: str) -> tuple[str, Any]:
    """One ``key=value`` override, the value read as YAML (``8`` an int, ``1e-3`` a float)."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise HyperparamError("override", f"{text!r} must look like key=value")
    return key.strip(), load_yaml(value, source=f"override {key.strip()}")


def is_zoo_file(loaded: dict[str, Any]) -> bool:
    """A Zoo file maps env ids to entries (every value a mapping); else it is one bare entry."""
    return bool(loaded) and all(isinstance(v, dict) for v in loaded.values())


def load_entry(path: str | Path, env_id: str | None) -> dict[str, Any]:
    """The raw hyperparameters of `env_id` in a Zoo file, or a bare mapping file as it is."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise HyperparamError(str(path), f"cannot read hyperparameters: {error.strerror or error}") from None
    loaded = load_yaml(text, source=str(path)) or {}
    if not isinstance(loaded, dict):
        raise HyperparamError(str(path), "expected a mapping of hyperparameters")
    if not is_zoo_file(loaded):
        return dict(loaded)
    if env_id not in loaded:
        raise HyperparamError(
            str(path), f"has no entry {env_id!r}; its entries are: {', '.join(map(str, loaded))}"
        )
    return dict(loaded[env_id])


def load_raw(path: str | Path | None, overrides: list[str], env_id: str | None = None) -> dict[str, Any]:
    """A file's entry (if any) with the overrides applied on top, not yet typed."""
    raw: dict[str, Any] = load_entry(path, env_id) if path else {}
    for text in overrides:
        key, value = parse_override(text)
        raw[key] = value
    return raw
