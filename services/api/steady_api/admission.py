"""What a run may ask the robots to run, checked when the run is created (422 naming the field).

The robot is the security boundary: every actor checks its assignment against its own allow-list
(`steady_actor.allowlist`) and refuses what is not on it. This check tells an operator early, with the
robot's own rules (the same functions): registered gymnasium ids that make their own env and Steady's
named wrappers (with keys their parser accepts) are allowed; no env kwarg may name code
(`module:attr`); a `module:factory` env or loader env (`GymV26Environment-v0`, ...), an env import
and a `module:Class` wrapper only when the api's settings list them (`STEADY_ALLOWED_ENV_FACTORIES`,
`STEADY_ALLOWED_ENV_IMPORTS`, `STEADY_ALLOWED_WRAPPERS`).
A run id must also be a safe folder name (never `.` or `..`): the api builds the run's folder from it.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from fastapi.exceptions import RequestValidationError
from steady_actor.allowlist import AssignmentRefused, check_env_kwargs, env_refusal
from steady_actor.envs.build import implicit_imports
from steady_actor.envs.errors import EnvSpecError
from steady_actor.envs.wrappers import parse_wrapper_spec
from steady_shared.params.run import ON_POLICY

from steady_api.schemas import SAFE_ID
from steady_api.settings import ApiSettings
from steady_api.spec import RunSpec

_SAFE_ID = re.compile(SAFE_ID)


def _error(loc: tuple[str | int, ...], msg: str, value: Any) -> dict[str, Any]:
    return {"type": "value_error", "loc": ("body", *loc), "msg": msg, "input": value}


def refusals(spec: RunSpec, settings: ApiSettings) -> list[dict[str, Any]]:
    """One 422 entry per thing the spec asks for that is not allowed; empty when all is."""
    errors = []
    if spec.run_id is not None and not _SAFE_ID.fullmatch(spec.run_id):
        errors.append(_error(("run_id",), "a run id must contain a character other than '.'", spec.run_id))
    reason = None if spec.env in settings.allowed_env_factories else env_refusal(spec.env)
    if reason is not None:
        errors.append(
            _error(
                ("env",),
                f"{reason} is not allowed: use a registered gymnasium id that makes its own env, or list it "
                "in STEADY_ALLOWED_ENV_FACTORIES (each robot must allow it too: steady-actor --allow-env)",
                spec.env,
            )
        )
    elif unknown := unregistered_env(spec.env, spec.env_imports):
        errors.append(_error(("env",), unknown, spec.env))
    try:
        check_env_kwargs(json.dumps(spec.env_kwargs))
    except AssignmentRefused as error:
        errors.append(_error(("env_kwargs",), str(error), spec.env_kwargs))
    for index, module in enumerate(spec.env_imports):
        if module not in settings.allowed_env_imports:
            errors.append(
                _error(
                    ("env_imports", index),
                    f"env import {module!r} is not allowed: list it in STEADY_ALLOWED_ENV_IMPORTS (each "
                    "robot must allow it too: steady-actor --allow-import)",
                    module,
                )
            )
    for index, wrapper in enumerate(spec.wrappers):
        if ":" not in wrapper:
            try:
                parse_wrapper_spec(wrapper)
            except EnvSpecError as error:
                errors.append(_error(("wrappers", index), str(error), wrapper))
        elif wrapper not in settings.allowed_wrappers:
            errors.append(
                _error(
                    ("wrappers", index),
                    f"wrapper {wrapper!r} is not allowed: use one of Steady's named wrappers, or list it in "
                    "STEADY_ALLOWED_WRAPPERS (each robot must allow it too: steady-actor --allow-wrapper)",
                    wrapper,
                )
            )
    if spec.demos is not None:
        if spec.algorithm in ON_POLICY:
            errors.append(
                _error(
                    ("demos",),
                    f"{spec.algorithm} learns on-policy: demonstrations need sac or td3",
                    spec.demos,
                )
            )
        elif demos_folder(settings, spec.demos) is None:
            errors.append(
                _error(
                    ("demos",),
                    f"no Minari dataset {spec.demos!r} in the api's demos folder {settings.demos_dir} "
                    "(a folder holding data/metadata.json; STEADY_DEMOS_DIR)",
                    spec.demos,
                )
            )
    return errors


def demos_folder(settings: ApiSettings, name: str) -> Path | None:
    """The dataset folder `name` names inside demos_dir, or None when there is no dataset there (or
    the name would climb out of it)."""
    root = settings.demos_dir.resolve()
    folder = (root / name).resolve()
    if root not in folder.parents or not (folder / "data" / "metadata.json").is_file():
        return None
    return folder


def unregistered_env(env: str, env_imports: list[str]) -> str | None:
    """Why a robot could not make `env`, when the api can tell (issue 16: such a run was accepted and
    stayed running while every robot exited 2): a gymnasium id that gymnasium does not know here, in
    a run that names no `env_imports` that could register it on the robot. None when it is known, or
    a factory, or registered by the run's imports (which the api does not import)."""
    if ":" in env or env_imports or implicit_imports(env):
        return None
    from gymnasium.envs.registration import registry

    if env in registry:
        return None
    near = sorted(name for name in registry if name.split("-v")[0] == env.split("-v")[0])
    hint = f" (known: {', '.join(near[:5])})" if near else ""
    return (
        f"no gymnasium env {env!r} is registered{hint}: a robot could not make it. If a package on the "
        "robot registers it, name that package in env_imports"
    )


def check_run_spec(spec: RunSpec, settings: ApiSettings) -> None:
    """Raise RequestValidationError (422) when the spec asks for anything not allowed."""
    errors = refusals(spec, settings)
    if errors:
        raise RequestValidationError(errors)


def run_folder(settings: ApiSettings, run_id: str) -> Path:
    """The run's folder under runs_dir; ValueError if it would lie anywhere else."""
    root = settings.runs_dir.resolve()
    folder = (root / run_id).resolve()
    if folder.parent != root:
        raise ValueError(f"run id {run_id!r} does not name a folder inside the runs folder")
    return folder
