"""`steady-local --algo`: the algorithm is checked, the hyperparameters are checked with its rules
before anything starts (exit 2 naming the key), the learner (or, with --api, the run spec) is told the
algorithm and (ppo/a2c) the worker count, which defaults to the entry's n_envs. Flag parsing only: no
process is started."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from steady_api.spec import RunSpec
from steady_launcher import main as launcher
from steady_launcher.main import build_parser, learner_command, run_params
from steady_launcher.with_api import run_spec
from steady_launcher.workers import worker_count
from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.params.sac import SACParams

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def args_for(*argv: str) -> Any:
    return build_parser().parse_args(list(argv))


def learner_flags(*argv: str) -> list[str]:
    args = args_for(*argv)
    args.actors, _ = worker_count(args, run_params(args))
    return learner_command(args, "r", Path("runs/r"), "tcp/127.0.0.1:7447")


def test_algo_defaults_to_sac_and_takes_only_known_algorithms(capsys: pytest.CaptureFixture[str]) -> None:
    assert args_for().algo == "sac"
    assert args_for("--algo", "a2c").algo == "a2c"
    with pytest.raises(SystemExit) as caught:
        args_for("--algo", "dqn")
    assert caught.value.code == 2 and "invalid choice: 'dqn'" in capsys.readouterr().err


def test_ppo_and_a2c_default_to_the_entrys_n_envs_workers() -> None:
    ppo = args_for("--algo", "ppo", "--hyperparams", str(CONFIGS / "ppo.yml"))
    params = run_params(ppo)
    assert isinstance(params, PPOParams) and worker_count(ppo, params) == (4, "n_envs of the hyperparameters")
    a2c = args_for("--algo", "a2c", "--hyperparams", str(CONFIGS / "a2c.yml"))
    a2c_params = run_params(a2c)
    assert isinstance(a2c_params, A2CParams) and worker_count(a2c, a2c_params)[0] == 8
    assert a2c_params.normalize is not None and a2c_params.normalize.gamma == 0.9
    given = args_for("--algo", "ppo", "--hyperparams", str(CONFIGS / "ppo.yml"), "--actors", "3")
    assert worker_count(given, run_params(given)) == (3, "--actors")
    sac = args_for("--hyperparams", str(CONFIGS / "sac.yml"))
    assert isinstance(run_params(sac), SACParams) and worker_count(sac, run_params(sac)) == (2, "the default")


def test_the_learner_is_told_the_algorithm_and_the_worker_count() -> None:
    ppo = learner_flags("--algo", "ppo", "--hyperparams", str(CONFIGS / "ppo.yml"), "--actors", "3")
    assert ppo[ppo.index("--algo") + 1] == "ppo"
    assert ppo[-2:] == ["-p", "n_envs=3"]  # after the file and -p: the learner waits for 3 workers
    tiny = learner_flags(
        "--algo", "a2c", "--hyperparams", str(CONFIGS / "a2c.yml"), "--hyperparams-entry", "Pendulum-tiny"
    )
    assert tiny[tiny.index("--env-id") + 1] == "Pendulum-tiny" and "n_envs=2" in tiny
    sac = learner_flags("--total-timesteps", "500")
    assert sac[sac.index("--algo") + 1] == "sac" and not any(part.startswith("n_envs") for part in sac)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--algo", "ppo", "-p", "clip_range=-1"], "hyperparameters for ppo: clip_range: must be > 0"),
        (["--algo", "a2c", "-p", "n_steps=2e63"], "hyperparameters for a2c: n_steps: must be 1..1000000"),
        (["--algo", "ppo", "-p", "batch_size=1"], "batch_size: must be > 1 with normalize_advantage"),
        (["--algo", "ppo", "-p", "env_wrapper=x"], "env_wrapper: cannot be set here: an environment wrapper"),
        (["-p", "n_envs=4"], "hyperparameters for sac: n_envs: cannot be set here"),
        (["--algo", "a2c", "-p", "clip_range=0.2"], "clip_range: unknown A2C hyperparameter"),
        (["--algo", "ppo", "--hyperparams", str(CONFIGS / "ppo.yml"), "--env", "Hopper-v4"], "has no entry"),
        (
            ["--algo", "ppo", "--api", "-p", "n_epochs=0"],
            "hyperparameters for ppo: n_epochs: must be 1..10000",
        ),
        (["--algo", "a2c", "--actors", "0"], "--actors must be >= 1"),
    ],
)
def test_bad_hyperparameters_stop_before_anything_starts(
    argv: list[str], words: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def no_start(*_: object, **__: object) -> None:
        raise AssertionError("a process was started")

    monkeypatch.setattr(launcher, "start", no_start)
    monkeypatch.setattr(launcher, "stop_event", no_start)
    with pytest.raises(SystemExit) as caught:
        launcher.main(argv)
    assert caught.value.code == 2
    assert words in capsys.readouterr().err


def test_api_run_specs_carry_the_algorithm_and_its_workers() -> None:
    ppo = run_spec(args_for("--algo", "ppo", "--hyperparams", str(CONFIGS / "ppo.yml")), "p")
    assert (ppo["algorithm"], ppo["workers"], ppo["total_timesteps"], ppo["exploration"]["name"]) == (
        "ppo",
        4,
        100_000,
        "gsde",
    )
    assert "n_envs" not in ppo["hyperparams"] and ppo["hyperparams"]["clip_range"] == 0.2
    assert RunSpec.model_validate(ppo).workers == 4
    a2c = run_spec(
        args_for(
            "--algo",
            "a2c",
            "--hyperparams",
            str(CONFIGS / "a2c.yml"),
            "--actors",
            "3",
            "--total-timesteps",
            "800",
        ),
        "a",
    )
    assert (a2c["workers"], a2c["total_timesteps"], a2c["hyperparams"]["normalize"]["norm_obs"]) == (
        3,
        800,
        True,
    )
    assert RunSpec.model_validate(a2c).algorithm == "a2c"
    gaussian = run_spec(args_for("--algo", "ppo"), "g")  # SB3's default: no gSDE
    assert (gaussian["workers"], gaussian["exploration"]["name"], gaussian["total_timesteps"]) == (
        1,
        "gaussian",
        100_000,
    )
    RunSpec.model_validate(gaussian)
    assert run_spec(args_for(), "s")["algorithm"] == "sac" and run_spec(args_for(), "s")["workers"] == 2
