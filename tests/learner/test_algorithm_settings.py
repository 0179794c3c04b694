"""`--algo`, `--rollout-timeout-s`, `--min-workers` and `--max-abs-action` reach the learner's settings
and are checked there."""

from pathlib import Path

import pytest
from steady_learner.settings import LearnerSettings, build_parser, settings_from_args


def settings_for(*argv: str) -> LearnerSettings:
    return settings_from_args(build_parser().parse_args(["--run-id", "r", *argv]))


def test_defaults_train_sac_and_wait_30_s_for_all_workers() -> None:
    settings = settings_for()
    assert settings.algorithm == "sac"
    assert settings.rollout_timeout_s == 30.0 and settings.min_workers == 1
    assert settings.max_abs_action == 1e6


def test_on_policy_flags_reach_the_settings() -> None:
    settings = settings_for(
        "--algo", "ppo", "--rollout-timeout-s", "0", "--min-workers", "3", "--max-abs-action", "50"
    )
    assert (settings.algorithm, settings.rollout_timeout_s, settings.min_workers) == ("ppo", 0.0, 3)
    assert settings.max_abs_action == 50.0
    assert settings_for("--algo", "a2c").algorithm == "a2c"


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (
            ["--rollout-timeout-s", "-1"],
            "rollout_timeout_s must be finite and >= 0 (0: wait forever), got -1",
        ),
        (["--rollout-timeout-s", "inf"], "rollout_timeout_s must be finite"),
        (["--rollout-timeout-s", "nan"], "rollout_timeout_s must be finite"),
        (["--min-workers", "-2"], "min_workers must be >= 0 (0: all workers), got -2"),
        (["--max-abs-action", "0"], "max_abs_action must be finite and > 0"),
    ],
)
def test_bad_values_are_refused_by_name(argv: list[str], words: str) -> None:
    with pytest.raises(ValueError, match=r"^" + words.replace("(", r"\(").replace(")", r"\)")):
        settings_for(*argv)


def test_an_unknown_algorithm_is_refused_by_the_cli(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exited:
        build_parser().parse_args(["--run-id", "r", "--algo", "ddpg"])
    assert exited.value.code == 2 and "invalid choice: 'ddpg'" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["-e", "sample_freq=8"], "sample_freq=8 disagrees with the hyperparameters' sde_sample_freq (-1)"),
        (["--exploration", "ou"], "--exploration ou: ppo explores with its policy's own distribution"),
        (["-e", "sigma=1"], "gsde: unknown parameter(s) sigma"),
    ],
)
def test_steady_learner_refuses_an_exploration_ppo_cannot_use(
    argv: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from steady_learner.main import main

    base = ["--run-id", "r", "--run-dir", str(tmp_path), "--algo", "ppo", "-p", "use_sde=true"]
    with pytest.raises(SystemExit) as exited:
        main([*base, "-p", "n_envs=2", *argv])
    assert exited.value.code == 2 and words in capsys.readouterr().err


def test_ppo_and_a2c_get_the_on_policy_algorithm_with_the_agreed_sample_freq() -> None:
    from steady_learner.main import build_algorithm
    from steady_learner.on_policy.algorithm import OnPolicyAlgorithm

    for algo in ("ppo", "a2c"):
        settings = settings_for("--algo", algo, "-e", "sample_freq=4")
        algorithm, exploration = build_algorithm(settings, None, ["use_sde=true", "sde_sample_freq=4"], None)
        assert isinstance(algorithm, OnPolicyAlgorithm) and algorithm.name == algo
        assert (exploration.name, exploration.sample_freq) == ("gsde", 4)
        assert (
            algorithm.hello_fields()["sde_sample_freq"] == 4 and algorithm.hello_fields()["algorithm"] == algo
        )


def test_sac_actors_are_told_sb3s_resample_interval() -> None:
    """A Zoo entry with use_sde and train_freq 8 (HalfCheetah's) resamples every 8 steps, as SB3's SAC
    does at each rollout start; an explicit sde_sample_freq and episodic rollouts keep theirs."""
    from steady_learner.main import build_algorithm

    cases = {
        ("use_sde=true", "train_freq=8"): 8,
        ("use_sde=true", "train_freq=8", "sde_sample_freq=16"): 16,
        ("use_sde=true", "train_freq=[1, episode]", "gradient_steps=-1"): -1,
    }
    for overrides, expected in cases.items():
        algorithm, exploration = build_algorithm(settings_for(), None, list(overrides), None)
        assert exploration.sample_freq == expected, overrides
        assert algorithm.hello_fields()["sde_sample_freq"] == expected, overrides
