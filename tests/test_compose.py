"""compose.yaml and the Dockerfiles, checked statically (the default suite needs no Docker engine;
`make compose-test` runs them for real): the services, their ordering, healthchecks and restart
policies; every Dockerfile builds from BASE_IMAGE as a non-root user and copies only what the
.dockerignore lets in; the run spec files validate with the api's RunSpec and become a learner
command line and robot assignments that parse and encode."""

from __future__ import annotations

import fnmatch
import importlib.util
import sys
import tomllib
from pathlib import Path
from types import ModuleType
from typing import Any, cast

import pytest
import yaml
from steady_actor.main import build_parser as actor_parser
from steady_learner.main import build_algorithm
from steady_learner.settings import build_parser as learner_parser
from steady_learner.settings import settings_from_args
from steady_shared.protocol.codec import encode
from steady_shared.protocol.messages import LearnerStatus

ROOT = Path(__file__).resolve().parents[1]
SPECS = ["configs/compose-run.json", "configs/compose-test-run.json"]
ROUTER = "tcp/router:7447"


def _compose() -> dict[str, Any]:
    return cast(dict[str, Any], yaml.safe_load((ROOT / "compose.yaml").read_text()))


def _services() -> dict[str, Any]:
    """The services `docker compose up` runs (not those of an opt-in profile)."""
    services = cast(dict[str, Any], _compose()["services"])
    return {name: service for name, service in services.items() if "profiles" not in service}


def _deploy_module(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, ROOT / "deploy" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _entry_points() -> dict[str, str]:
    scripts: dict[str, str] = {}
    for pyproject in [ROOT / "shared" / "pyproject.toml", *ROOT.glob("services/*/pyproject.toml")]:
        scripts.update(tomllib.loads(pyproject.read_text())["project"].get("scripts", {}))
    return scripts


def _instructions(dockerfile: Path) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) with continuation lines joined and comments dropped."""
    joined: list[str] = []
    carry = ""
    for line in dockerfile.read_text().splitlines():
        if line.lstrip().startswith("#") or not line.strip():
            continue
        if line.endswith("\\"):
            carry += line[:-1] + " "
            continue
        joined.append(carry + line)
        carry = ""
    return [(line.split(None, 1)[0].upper(), line.split(None, 1)[1]) for line in joined]


def _final_stage(dockerfile: Path) -> list[tuple[str, str]]:
    instructions = _instructions(dockerfile)
    last_from = max(i for i, (word, _) in enumerate(instructions) if word == "FROM")
    return instructions[last_from:]


def _dockerignored(path: str) -> bool:
    """Whether .dockerignore keeps `path` (relative, a file or folder) out of the build context:
    the last pattern matching the path or one of its parents decides, as Docker's matcher does."""
    patterns = [line.strip() for line in (ROOT / ".dockerignore").read_text().splitlines() if line.strip()]
    patterns = [p for p in patterns if not p.startswith("#")]
    parts = Path(path).parts
    candidates = ["/".join(parts[: i + 1]) for i in range(len(parts))]
    ignored = False
    for pattern in patterns:
        negate = pattern.startswith("!")
        body = pattern.removeprefix("!").rstrip("/")
        for candidate in candidates:
            if fnmatch.fnmatch(candidate, body) or (
                body.startswith("**/") and fnmatch.fnmatch(candidate.rsplit("/", 1)[-1], body[3:])
            ):
                ignored = not negate
                break
    return ignored


def _built_services() -> dict[str, tuple[Any, Path]]:
    return {
        name: (service, ROOT / service["build"]["context"] / service["build"]["dockerfile"])
        for name, service in _services().items()
        if "build" in service
    }


def test_the_services_and_their_order() -> None:
    services = _services()
    assert set(services) == {"router", "api", "setup", "learner", "robot"}
    conditions = {
        name: {dep: spec["condition"] for dep, spec in service.get("depends_on", {}).items()}
        for name, service in services.items()
    }
    assert conditions == {
        "router": {},
        "api": {"router": "service_healthy", "postgres": "service_healthy"},
        "setup": {"api": "service_healthy"},
        "learner": {"router": "service_healthy", "setup": "service_completed_successfully"},
        "robot": {"api": "service_healthy", "setup": "service_completed_successfully"},
    }
    for name in ("router", "api"):
        assert services[name]["healthcheck"]["test"][0] == "CMD", name
    # one robot service, scaled with --scale robot=N; two by default
    assert services["robot"]["deploy"]["replicas"] == 2
    assert {"runs", "api-data", "setup"} <= set(_compose()["volumes"])
    assert "runs:/app/runs" in services["learner"]["volumes"]
    assert "api-data:/app/data" in services["api"]["volumes"]


def test_restart_policies() -> None:
    services = _services()
    assert services["learner"]["restart"] == "on-failure"  # resumes from its checkpoint
    assert services["robot"]["restart"] == "on-failure"  # deploy/compose_robot.sh exits 0 when refused
    assert services["setup"]["restart"] == "no"  # a one-shot: its failure must stop the up
    assert services["router"]["restart"] == services["api"]["restart"] == "unless-stopped"
    for name, service in services.items():
        assert service.get("init") is True, name  # signals reach the process, zombies are reaped


def test_every_dockerfile_builds_from_base_image_as_a_non_root_user() -> None:
    scripts = _entry_points()
    for name, (service, dockerfile) in _built_services().items():
        assert dockerfile.is_file(), name
        instructions = _instructions(dockerfile)
        assert instructions[0] == ("ARG", "BASE_IMAGE=python:3.11-slim"), name
        assert all(args.startswith("${BASE_IMAGE}") for word, args in instructions if word == "FROM"), name
        final = _final_stage(dockerfile)
        users = [args for word, args in final if word == "USER"]
        assert users == ["steady"], name
        assert any("useradd --uid 10001" in args for word, args in final if word == "RUN"), name
        entrypoint = [args for word, args in final if word == "ENTRYPOINT"]
        assert len(entrypoint) == 1 and yaml.safe_load(entrypoint[0])[0] in scripts, name
        for word, args in instructions:
            if word == "COPY" and not args.startswith("--from="):
                source = args.split()[0]
                assert (ROOT / source).exists(), (name, source)
                assert not _dockerignored(source), (name, source)
        assert service["build"]["args"]["BASE_IMAGE"] == "${STEADY_BASE_IMAGE:-python:3.11-slim}", name


def test_every_image_is_built_here_and_overridden_entrypoints_are_in_it() -> None:
    """setup runs the api's image (compose builds it once, for the api, and never pulls it)."""
    built = {service["image"]: dockerfile for service, dockerfile in _built_services().values()}
    for name, service in _services().items():
        assert service["image"] in built, name
        dockerfile = built[service["image"]]
        entrypoint = service.get("entrypoint")
        if entrypoint is None:
            continue
        script = next(part for part in entrypoint if part.startswith("/app/deploy/"))
        copied = {args.split()[-1] for word, args in _final_stage(dockerfile) if word == "COPY"}
        assert script in copied, (name, script)
        assert (ROOT / script.removeprefix("/app/")).is_file(), (name, script)


def test_the_dockerignore_keeps_the_context_small() -> None:
    for path in (".venv", "runs", ".git", "tests", "bench", "docs", "services/api/steady_api/__pycache__"):
        assert _dockerignored(path), path
    for path in ("shared/steady_shared", "services/actor", "configs/sac.yml", "deploy/compose_setup.py"):
        assert not _dockerignored(path), path
    assert _dockerignored("services/actor/steady_actor.egg-info")


def test_the_actor_image_carries_no_torch() -> None:
    actor = tomllib.loads((ROOT / "services" / "actor" / "pyproject.toml").read_text())["project"]
    requirements = [*actor["dependencies"], *actor["optional-dependencies"]["bullet"]]
    assert not [r for r in requirements if r.split("[")[0].lower().startswith(("torch", "stable"))]
    dockerfile = (ROOT / "services" / "actor" / "Dockerfile").read_text()
    assert "torch" not in dockerfile.replace("No torch", "").replace("no torch", "")


def test_the_learner_image_takes_cpu_torch_by_default() -> None:
    instructions = _instructions(ROOT / "services" / "learner" / "Dockerfile")
    args = {a.split("=", 1)[0]: a.split("=", 1)[1] for word, a in instructions if word == "ARG" and "=" in a}
    assert args["TORCH"] == "cpu" and args["TORCH_VERSION"] == "2.13.0"
    assert args["TORCH_CPU_INDEX"] == "https://download.pytorch.org/whl/cpu"
    assert _services()["learner"]["build"]["args"]["TORCH"] == "${STEADY_TORCH:-cpu}"


@pytest.mark.parametrize("spec_file", SPECS)
def test_the_run_spec_validates_and_the_api_admits_it(spec_file: str) -> None:
    from steady_api.admission import check_run_spec
    from steady_api.settings import ApiSettings
    from steady_api.spec import RunSpec

    setup = _deploy_module("compose_setup")
    spec = setup.load_spec(ROOT / spec_file)
    check_run_spec(RunSpec.model_validate(spec), ApiSettings())
    assert spec["run_id"] and spec["workers"] >= 4  # room for --scale robot=4


@pytest.mark.parametrize("spec_file", SPECS)
def test_the_learner_command_setup_writes_parses_and_its_status_encodes(spec_file: str) -> None:
    """The learner trains what the api stored: the api's learner_argv as a Zenoh client of the
    router; its budget is an int, so its first status message encodes (configs/sac.yml's
    `n_timesteps: !!float 1e6` once made it fail)."""
    setup = _deploy_module("compose_setup")
    spec = setup.load_spec(ROOT / spec_file)
    command = setup.learner_command(spec, f"/app/runs/{spec['run_id']}", ROUTER)
    args = learner_parser().parse_args(command)
    settings = settings_from_args(args)
    assert settings.run_id == spec["run_id"] and str(settings.run_dir) == f"/app/runs/{spec['run_id']}"
    assert settings.zenoh.mode == "client" and settings.zenoh.connect == (ROUTER,)
    assert settings.zenoh.listen == () and settings.resume
    algorithm, _ = build_algorithm(settings, args.hyperparams, args.param, args.env_id)
    assert algorithm.total_timesteps == spec["total_timesteps"]
    encode(
        LearnerStatus(
            run_id=settings.run_id,
            seq=0,
            num_timesteps=0,
            total_timesteps=algorithm.total_timesteps,
            n_updates=0,
            weights_version=-1,
            episodes=0,
            counters={},
            metrics={},
        )
    )


@pytest.mark.parametrize("spec_file", SPECS)
def test_a_robot_assignment_for_the_spec_parses(spec_file: str) -> None:
    from steady_api import models
    from steady_api.routers.workers import actor_argv, env_seed, run_slot_seed
    from steady_api.schemas import ZenohEndpoints
    from steady_api.spec import RunSpec

    setup = _deploy_module("compose_setup")
    spec = RunSpec.model_validate(setup.load_spec(ROOT / spec_file))
    run = models.Run(id=spec.run_id)
    seeds = set()
    for slot in range(spec.workers):
        worker = models.Worker(actor_id=f"robot-{slot}", slot=slot, noise_seed=run_slot_seed(spec, slot))
        zenoh = ZenohEndpoints(mode="client", connect=[ROUTER], listen=[])
        argv = actor_argv(run, spec, worker, zenoh)
        args = actor_parser().parse_args(argv)
        assert args.zenoh_mode == "client" and args.zenoh_connect == [ROUTER] and args.zenoh_listen == []
        assert args.seed == env_seed(spec.seed, slot)
        seeds.add(args.noise_seed)
    assert len(seeds) == spec.workers  # a noise stream per worker


def test_the_api_settings_compose_passes_are_valid(monkeypatch: pytest.MonkeyPatch) -> None:
    from steady_api.settings import ApiSettings

    environment = _services()["api"]["environment"]
    for key, value in environment.items():
        value = str(value)
        if value.startswith("${"):  # ${NAME:-default} or ${NAME:?message}
            name, _, default = value[2:-1].partition(":")
            value = "compose-token" if default.startswith("?") else default.removeprefix("-")
            assert name == key
        monkeypatch.setenv(key, value)
    settings = ApiSettings()
    assert settings.executor == "external" and settings.zenoh_mode == "client"
    assert settings.zenoh_connect == [ROUTER] and settings.zenoh_listen == []
    assert settings.external_learner_connect == [ROUTER] and settings.port == 8000
    assert settings.actor_zenoh_mode == "client" and settings.actor_zenoh_listen == []
    assert settings.database_url == "sqlite:////app/data/steady-api.db"
    assert str(settings.runs_dir) == "/app/runs"


def test_the_learner_settings_setup_takes_from_compose_are_valid(monkeypatch: pytest.MonkeyPatch) -> None:
    from steady_api.settings import ApiSettings

    setup = _deploy_module("compose_setup")
    for key, value in _services()["setup"]["environment"].items():
        value = str(value)
        if value.startswith("${"):
            value = "compose-token" if ":?" in value else value[2:-1].partition(":-")[2]
        monkeypatch.setenv(key, value)
    settings = ApiSettings()
    assert settings.learner_torch_threads == 1 and settings.learner_extra_args == []
    monkeypatch.setenv("STEADY_LEARNER_EXTRA_ARGS", '["--device", "cuda"]')
    spec = setup.load_spec(ROOT / SPECS[0])
    command = setup.learner_command(spec, "/app/runs/compose", ROUTER)
    assert learner_parser().parse_args(command).device == "cuda"


def _secure() -> dict[str, Any]:
    return cast(dict[str, Any], yaml.safe_load((ROOT / "compose.secure.yaml").read_text()))


def test_the_secure_override_gives_each_service_only_its_own_secrets() -> None:
    """compose.secure.yaml: the certs one-shot writes one volume per service; the CA's key stays in a
    volume no other service mounts; router, api, learner and robots read their folder read-only."""
    secure = _secure()["services"]
    base = _services()
    assert set(secure) - set(base) == {"certs"}
    assert set(secure["certs"]["volumes"]) == {
        f"secrets-{role}:/secrets/{role}" for role in ("ca", "router", "api", "learner", "robot")
    }
    for name in ("router", "api", "learner", "robot"):
        role = "robot" if name == "robot" else name
        assert secure[name]["environment"]["STEADY_ZENOH_SECURITY"] == f"/secrets/{role}", name
        assert secure[name]["volumes"] == [f"secrets-{role}:/secrets/{role}:ro"], name
    assert secure["router"]["depends_on"] == {"certs": {"condition": "service_completed_successfully"}}
    assert secure["robot"]["environment"]["STEADY_ROBOT_PREFIX"] == "worker-"  # steady-certs' users
    assert secure["certs"]["restart"] == "no" and secure["certs"]["image"] == base["router"]["image"]
    final = _final_stage(ROOT / "shared" / "Dockerfile")
    assert "/app/deploy/compose_certs.sh" in {args.split()[-1] for word, args in final if word == "COPY"}
    assert any("/secrets/robot" in args and "chown" in args for word, args in final if word == "RUN")


def test_the_secure_learner_and_api_take_the_security_folder(monkeypatch: pytest.MonkeyPatch) -> None:
    from steady_api.settings import ApiSettings

    secure = _secure()["services"]
    setup = _deploy_module("compose_setup")  # setup runs without the secrets; the learner reads them
    command = setup.learner_command(setup.load_spec(ROOT / SPECS[0]), "/app/runs/compose", ROUTER)
    monkeypatch.setenv("STEADY_ZENOH_SECURITY", secure["learner"]["environment"]["STEADY_ZENOH_SECURITY"])
    assert learner_parser().parse_args(command).zenoh_security == "/secrets/learner"
    assert "zenoh_security" in ApiSettings.model_fields  # STEADY_ZENOH_SECURITY


@pytest.mark.process  # steady-certs runs openssl
def test_the_secure_api_serves_https_that_setup_and_robots_verify(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 15 item 7: the robots fetched their Zenoh password from http://api:8000. With
    compose.secure.yaml the api serves HTTPS with steady-certs' certificate (compose_certs.sh names
    it for `api`), its healthcheck and setup verify it against the CA, and the robots' URL is https
    (steady-actor verifies it against its security folder's ca.pem). The api's settings from these
    files are valid, and the same api without the certificate is refused at start."""
    from steady_api.settings import ApiSettings
    from steady_shared.zenoh.certs import HTTPS_CERT_FILE, HTTPS_KEY_FILE, generate

    secure, base = _secure()["services"], _services()
    api_env = {**base["api"]["environment"], **secure["api"]["environment"]}
    assert api_env["STEADY_TLS_CERT"] == f"/secrets/api/{HTTPS_CERT_FILE}"
    assert api_env["STEADY_TLS_KEY"] == f"/secrets/api/{HTTPS_KEY_FILE}"
    health = secure["api"]["healthcheck"]["test"][-1]
    assert "https://localhost:8000/readyz" in health and "cafile='/secrets/api/ca.pem'" in health
    assert secure["setup"]["environment"] == {
        "STEADY_API_URL": "https://api:8000",
        "STEADY_API_CA": "/secrets/robot/ca.pem",
        "STEADY_ROBOT_POOL": "worker-",  # the robots' token: only the ids steady-certs issued
        "STEADY_ROBOTS": "${STEADY_ROBOTS:-8}",
    }
    assert secure["certs"]["environment"] == {"STEADY_ROBOTS": "${STEADY_ROBOTS:-8}"}
    assert secure["setup"]["volumes"] == ["secrets-robot:/secrets/robot:ro"]
    assert secure["robot"]["environment"]["STEADY_API_URL"] == "https://api:8000"
    certs_script = (ROOT / "deploy" / "compose_certs.sh").read_text()
    assert "--api-name api" in certs_script and "--api-name localhost" in certs_script
    generate(tmp_path, robots=1, router_names=("router",), api_names=("api", "localhost"))
    for name, value in api_env.items():
        if name.startswith("STEADY_") and name != "STEADY_ADMIN_TOKEN":
            monkeypatch.setenv(name, str(value).replace("/secrets/api", str(tmp_path / "api")))
    monkeypatch.setenv("STEADY_ADMIN_TOKEN", "t")
    assert ApiSettings().tls_cert == tmp_path / "api" / HTTPS_CERT_FILE
    for name in ("STEADY_TLS_CERT", "STEADY_TLS_KEY"):
        monkeypatch.delenv(name)
    with pytest.raises(ValueError, match="would send the passwords in clear"):
        ApiSettings()


def test_the_postgres_profile(monkeypatch: pytest.MonkeyPatch) -> None:
    """`--profile postgres`: the api waits for a healthy PostgreSQL when the profile is on (and only
    then: required false), the database lives in a volume, nothing is published to the host, and
    the api image has the driver."""
    from steady_api.settings import ApiSettings

    postgres = _compose()["services"]["postgres"]
    assert postgres["profiles"] == ["postgres"] and "ports" not in postgres
    assert postgres["volumes"] == ["postgres-data:/var/lib/postgresql/data"]
    assert "postgres-data" in _compose()["volumes"]
    assert "pg_isready -h 127.0.0.1" in postgres["healthcheck"]["test"][1]
    assert _services()["api"]["depends_on"]["postgres"] == {"condition": "service_healthy", "required": False}
    assert "/src/services/api[postgres]" in (ROOT / "services" / "api" / "Dockerfile").read_text()
    url = "postgresql+psycopg://steady:pw@postgres:5432/steady"
    monkeypatch.setenv("STEADY_DATABASE_URL", url)
    assert ApiSettings().database_url == url and not ApiSettings().is_sqlite
