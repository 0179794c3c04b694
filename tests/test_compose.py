"""compose.yaml is checked statically (no Docker engine here): every service builds from a Dockerfile
that exists, runs an entry point the packages define, and the flags it passes parse."""

import tomllib
from pathlib import Path

import pytest
import yaml
from steady_actor.main import build_parser as actor_parser
from steady_learner.settings import build_parser as learner_parser

ROOT = Path(__file__).resolve().parents[1]


def _entry_points() -> dict[str, str]:
    scripts: dict[str, str] = {}
    for pyproject in [ROOT / "shared" / "pyproject.toml", *ROOT.glob("services/*/pyproject.toml")]:
        scripts.update(tomllib.loads(pyproject.read_text())["project"].get("scripts", {}))
    return scripts


def _entrypoint(dockerfile: Path) -> str:
    for line in dockerfile.read_text().splitlines():
        if line.startswith("ENTRYPOINT"):
            return str(yaml.safe_load(line.removeprefix("ENTRYPOINT").strip())[0])
    raise AssertionError(f"{dockerfile} has no ENTRYPOINT")


def test_every_service_builds_from_a_dockerfile_with_a_known_entry_point() -> None:
    compose = yaml.safe_load((ROOT / "compose.yaml").read_text())
    scripts = _entry_points()
    assert {"router", "api", "learner", "robot-0", "robot-1"} <= set(compose["services"])
    for name, service in compose["services"].items():
        dockerfile = ROOT / service["build"]["context"] / service["build"]["dockerfile"]
        assert dockerfile.is_file(), name
        assert _entrypoint(dockerfile) in scripts, name
        for copied in (
            line.split()[1] for line in dockerfile.read_text().splitlines() if line.startswith("COPY")
        ):
            assert (ROOT / copied).exists(), (name, copied)
        for dependency in service.get("depends_on", {}):
            assert dependency in compose["services"], (name, dependency)


def test_the_flags_compose_passes_parse() -> None:
    compose = yaml.safe_load((ROOT / "compose.yaml").read_text())["services"]
    learner = learner_parser().parse_args(compose["learner"]["command"])
    assert learner.zenoh_mode == "client" and learner.zenoh_connect == ["tcp/router:7447"]
    assert (ROOT / "configs" / "sac.yml").is_file()
    for robot in ("robot-0", "robot-1"):
        actor = actor_parser().parse_args(compose[robot]["command"])
        assert actor.run_id == learner.run_id and actor.zenoh_connect == ["tcp/router:7447"]


def test_the_api_settings_compose_passes_are_valid(monkeypatch: pytest.MonkeyPatch) -> None:
    from steady_api.settings import ApiSettings

    environment = yaml.safe_load((ROOT / "compose.yaml").read_text())["services"]["api"]["environment"]
    for key, value in environment.items():
        monkeypatch.setenv(key, "compose-token" if key == "STEADY_ADMIN_TOKEN" else str(value))
    settings = ApiSettings()
    assert settings.executor == "external" and settings.zenoh_mode == "client"
    assert settings.zenoh_connect == ["tcp/router:7447"] and settings.zenoh_listen == []
    assert settings.external_learner_connect == ["tcp/router:7447"] and settings.port == 8000
