"""A run spec from a YAML or JSON file and/or command-line flags, as the body of ``POST /runs``.

The server validates the whole spec; here the hyperparameters are already checked and typed with the
rules the api and the learner use for the spec's algorithm (`steady_shared.params.by_algorithm`: SAC's,
PPO's or A2C's), so a bad one is named before anything is sent. Flags override the file's values;
``KEY=VALUE`` values are read as JSON when they parse (``3e-4``, ``true``, ``[64, 64]``) and as
strings otherwise. YAML files are read safely, with ``1e-3``
a number (YAML 1.2), as the learner reads them.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from steady_shared.params.by_algorithm import parse_for
from steady_shared.params.sac import RUN_SPEC_REFUSED, HyperparamError
from steady_shared.params.zoo_file import load_yaml


class SpecError(ValueError):
    """The spec file or a flag cannot be read (the message names the file or flag)."""


def parse_value(text: str) -> Any:
    """``"3e-4"`` -> 0.0003, ``"true"`` -> True, ``"[64, 64]"`` -> [64, 64], ``"tanh"`` -> ``"tanh"``."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_assignment(text: str, flag: str) -> tuple[str, Any]:
    """``"learning_rate=3e-4"`` -> ``("learning_rate", 0.0003)``."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise SpecError(f"{flag} expects KEY=VALUE, got {text!r}")
    return key.strip(), parse_value(value.strip())


def load_spec_file(path: Path) -> dict[str, Any]:
    """Read a spec mapping from ``path``: JSON for ``.json`` files, YAML (needs PyYAML) otherwise."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise SpecError(f"cannot read spec file {path}: {exc.strerror or exc}") from exc
    if path.suffix.lower() == ".json" or text.lstrip().startswith("{"):
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise SpecError(f"{path}: not valid JSON: {exc}") from exc
    else:
        try:
            data = load_yaml(text, source=str(path))
        except ImportError as exc:
            raise SpecError(
                f"{path}: reading YAML needs PyYAML (pip install 'steady-cli[yaml]'), or give a .json file"
            ) from exc
        except HyperparamError as exc:
            raise SpecError(str(exc)) from exc
    if not isinstance(data, dict):
        raise SpecError(f"{path}: a run spec must be a mapping, got {type(data).__name__}")
    return data


def build_spec(
    file: Path | None,
    *,
    scalars: dict[str, Any],
    hyperparams: list[str],
    env_kwargs: list[str],
    exploration: str | None,
    exploration_params: list[str],
    nested: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Merge the file (if any) with the flags; a flag left unset (None) keeps the file's value.
    `nested` holds the values of fields inside a section, by dotted path (``eval.every_steps``)."""
    spec = load_spec_file(file) if file is not None else {}
    spec.update({key: value for key, value in scalars.items() if value is not None})

    def merged(key: str, assignments: list[str], flag: str) -> None:
        if not assignments:
            return
        current = spec.get(key) or {}
        if not isinstance(current, dict):
            raise SpecError(f"spec field {key!r} must be a mapping to combine with {flag}")
        spec[key] = {**current, **dict(parse_assignment(text, flag) for text in assignments)}

    merged("hyperparams", hyperparams, "-p/--param")
    if "hyperparams" in spec:
        algorithm = spec.get("algorithm", "sac")
        try:
            spec["hyperparams"] = parse_for(algorithm, spec["hyperparams"], refuse=RUN_SPEC_REFUSED)
        except HyperparamError as exc:
            where = "" if exc.key == "algorithm" else "hyperparams."
            raise SpecError(f"{where}{exc}") from exc
    merged("env_kwargs", env_kwargs, "--env-kwarg")
    if exploration is not None or exploration_params:
        current = spec.get("exploration") or {}
        if not isinstance(current, dict):
            raise SpecError("spec field 'exploration' must be a mapping {name, params}")
        params = dict(current.get("params") or {})
        params.update(dict(parse_assignment(text, "--exploration-param") for text in exploration_params))
        spec["exploration"] = {**current, "params": params}
        if exploration is not None:
            spec["exploration"]["name"] = exploration
    for path, value in (nested or {}).items():
        if value is None:
            continue
        section, key = path.split(".")
        current = spec.get(section) or {}
        if not isinstance(current, dict):
            raise SpecError(f"spec field {section!r} must be a mapping to combine with --{key}")
        spec[section] = {**current, key: value}
    return spec
