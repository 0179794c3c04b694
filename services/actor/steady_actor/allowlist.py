"""What this robot agrees to run when an api assigns it work: the robot decides, never the api.

An Assignment's argv is checked before anything in it is used:

- only the flags in `FORWARDED_FLAGS` may come from the api (those `actor_argv` writes); any other
  flag (`--summary-file`, `--zenoh-config`, `--allow-*`, ...) or a stray argument is refused;
- `--env`: a gymnasium id (no `module:` part: `gym.make` then only looks it up in the registry that
  installed packages filled) is allowed, except the ids whose entry point makes another env named in
  its arguments (`LOADER_ENVS`: gymnasium's `GymV21Environment-v0` / `GymV26Environment-v0`, which with
  shimmy installed import any module an `env_id` names); those and a `module:factory` only if this
  robot lists them;
- `--env-kwargs`: a JSON object; no string in it (at any depth) may name code as `module:attr` does;
- `--env-import MODULE`: only modules this robot lists;
- `--wrapper`: Steady's named wrappers (`history`, `continuity_penalty,weight=W`, `time_feature`)
  are allowed; a `module:Class` only if this robot lists it.

The robot's operator extends the lists on the robot only: `--allow-env`, `--allow-import`,
`--allow-wrapper` (repeatable) on steady-actor's own command line, `STEADY_ACTOR_ALLOW_ENVS`,
`STEADY_ACTOR_ALLOW_IMPORTS`, `STEADY_ACTOR_ALLOW_WRAPPERS` (comma-separated) in its environment, or
a JSON file `{"envs": [...], "imports": [...], "wrappers": [...]}` named by `--allow-file` or
`STEADY_ACTOR_ALLOW_FILE`. A refusal raises `AssignmentRefused` naming what and why.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

VALUE_FLAGS = frozenset(
    {
        "--run-id",
        "--actor-id",
        "--env",
        "--env-kwargs",
        "--env-import",
        "--wrapper",
        "--seed",
        "--noise-seed",
        "--control-hz",
        "--zenoh-mode",
        "--zenoh-connect",
        "--zenoh-listen",
        "--zenoh-user",
        "--role",
        "--barrier",
    }
)
"""Flags with a value that an Assignment may carry (`--role` only as the robot asked for it:
`register.validate_argv` refuses any other)."""
SWITCH_FLAGS = frozenset({"--sync-at-reset"})
"""Flags without a value that an Assignment may carry."""
FORWARDED_FLAGS = VALUE_FLAGS | SWITCH_FLAGS
GYM_ID = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-/]*")
CODE_PATH = re.compile(r"\s*[A-Za-z_][\w.]*\s*:\s*[A-Za-z_][\w.]*\s*")
"""A string written as `module:attr` (gymnasium, shimmy and SB3 read such strings as code to import)."""
LOADER_ENVS = frozenset({"GymV21Environment-v0", "GymV22Environment-v0", "GymV26Environment-v0"})
"""Registered ids whose env is another env named in its kwargs (shimmy's gym compatibility envs)."""
LOADER_ENTRY_POINTS = ("shimmy.",)
"""Entry-point prefixes of registered envs that load other envs or modules by name."""
ENV_PREFIX = "STEADY_ACTOR_ALLOW_"
FILE_VARIABLE = "STEADY_ACTOR_ALLOW_FILE"


class AssignmentRefused(ValueError):
    """This robot will not run what the assignment asks for; the message says what and why."""


@dataclass(frozen=True)
class AllowList:
    """What this robot runs beyond the defaults (registered gymnasium ids, Steady's named wrappers)."""

    envs: frozenset[str] = field(default_factory=frozenset)
    imports: frozenset[str] = field(default_factory=frozenset)
    wrappers: frozenset[str] = field(default_factory=frozenset)

    @classmethod
    def gather(
        cls,
        *,
        envs: Iterable[str] = (),
        imports: Iterable[str] = (),
        wrappers: Iterable[str] = (),
        file: str | Path | None = None,
        environ: Mapping[str, str] | None = None,
    ) -> AllowList:
        """The robot's own list: the given entries (its command line), its environment and its file."""
        environ = os.environ if environ is None else environ
        found: dict[str, set[str]] = {"envs": set(envs), "imports": set(imports), "wrappers": set(wrappers)}
        for kind in found:
            found[kind].update(
                p.strip() for p in environ.get(ENV_PREFIX + kind.upper(), "").split(",") if p.strip()
            )
        path = file if file is not None else environ.get(FILE_VARIABLE) or None
        if path is not None:
            for kind, entries in _read_file(Path(path)).items():
                found[kind].update(entries)
        return cls(**{kind: frozenset(entries) for kind, entries in found.items()})


def _read_file(path: Path) -> dict[str, list[str]]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"cannot read the allow-list file {path}: {error}") from None
    if not isinstance(data, dict) or set(data) - {"envs", "imports", "wrappers"}:
        raise ValueError(f"the allow-list file {path} must be a JSON object with envs, imports, wrappers")
    for kind, entries in data.items():
        if not isinstance(entries, list) or not all(isinstance(e, str) for e in entries):
            raise ValueError(f"{kind} in the allow-list file {path} must be a list of strings")
    return data


def forwarded(argv: list[str]) -> dict[str, list[str]]:
    """The Assignment's flags and their values; AssignmentRefused for anything not forwardable."""
    values: dict[str, list[str]] = {}
    index = 0
    while index < len(argv):
        part = argv[index]
        name, equals, inline = part.partition("=")
        if not name.startswith("--"):
            raise AssignmentRefused(f"unexpected argument {part!r} in the assignment")
        if name not in FORWARDED_FLAGS:
            allowed = ", ".join(sorted(FORWARDED_FLAGS))
            raise AssignmentRefused(f"the api may not set {name} on this robot (it may set: {allowed})")
        if name in SWITCH_FLAGS:
            if equals:
                raise AssignmentRefused(f"{name} takes no value")
            values.setdefault(name, []).append("")
            index += 1
            continue
        if equals:
            value = inline
            index += 1
        elif index + 1 < len(argv):
            value = argv[index + 1]
            index += 2
        else:
            raise AssignmentRefused(f"{name} has no value in the assignment")
        if value.startswith("--"):
            raise AssignmentRefused(f"{name} is followed by {value!r}, not a value")
        values.setdefault(name, []).append(value)
    return values


def env_refusal(env: str) -> str | None:
    """Why `env` needs a place on an allow-list (None: a gymnasium id that makes its own env)."""
    if ":" in env:
        return f"env factory {env!r}"
    if not GYM_ID.fullmatch(env):
        return f"env {env!r} (not a gymnasium id)"
    if env in LOADER_ENVS or _loader_entry_point(env):
        return f"env {env!r} (it makes whatever env its arguments name, a module to import)"
    return None


def check_env(env: str, allow: AllowList) -> None:
    """A gymnasium id that makes its own env, or one this robot lists (a `module:factory`, a loader)."""
    reason = None if env in allow.envs else env_refusal(env)
    if reason is not None:
        raise AssignmentRefused(
            f"{reason} is not on this robot's allow-list "
            "(add it on the robot: --allow-env, STEADY_ACTOR_ALLOW_ENVS or the allow-list file)"
        )


def _loader_entry_point(env: str) -> bool:
    """The registered entry point of `env` (when gymnasium is importable here) loads envs by name."""
    try:
        from gymnasium.envs.registration import registry
    except ImportError:  # pragma: no cover - the robot package depends on gymnasium
        return False
    spec = registry.get(env)
    entry = getattr(spec, "entry_point", None)
    return isinstance(entry, str) and entry.startswith(LOADER_ENTRY_POINTS)


def check_env_kwargs(text: str) -> None:
    """`--env-kwargs`: a JSON object in which no string, at any depth, names code (`module:attr`)."""
    try:
        kwargs = json.loads(text)
    except ValueError as error:
        raise AssignmentRefused(f"--env-kwargs is not JSON: {error}") from None
    if not isinstance(kwargs, dict):
        raise AssignmentRefused(f"--env-kwargs must be a JSON object, got {type(kwargs).__name__}")
    pending: list[tuple[str, object]] = [("env_kwargs", kwargs)]
    while pending:
        where, value = pending.pop()
        if isinstance(value, dict):
            pending += [(f"{where}.{key}", item) for key, item in value.items()]
        elif isinstance(value, list):
            pending += [(f"{where}[{i}]", item) for i, item in enumerate(value)]
        elif isinstance(value, str) and CODE_PATH.fullmatch(value):
            raise AssignmentRefused(f"{where} is {value!r}, which names code (module:attr): refused")


def check_assignment(argv: list[str], allow: AllowList) -> None:
    """Refuse (AssignmentRefused) an Assignment's argv that asks for anything this robot does not run."""
    values = forwarded(argv)
    for env in values.get("--env", []):
        check_env(env, allow)
    for text in values.get("--env-kwargs", []):
        check_env_kwargs(text)
    for module in values.get("--env-import", []):
        if module not in allow.imports:
            raise AssignmentRefused(
                f"env import {module!r} is not on this robot's allow-list "
                "(add it on the robot: --allow-import, STEADY_ACTOR_ALLOW_IMPORTS or the allow-list file)"
            )
    for wrapper in values.get("--wrapper", []):
        if ":" in wrapper:
            if wrapper not in allow.wrappers:
                raise AssignmentRefused(
                    f"wrapper {wrapper!r} is not on this robot's allow-list (add it on the robot: "
                    "--allow-wrapper, STEADY_ACTOR_ALLOW_WRAPPERS or the allow-list file)"
                )
            continue
        from steady_actor.envs.errors import EnvSpecError
        from steady_actor.envs.wrappers import parse_wrapper_spec

        try:
            parse_wrapper_spec(wrapper)
        except EnvSpecError as error:
            raise AssignmentRefused(f"wrapper {wrapper!r}: {error}") from None
