"""RL Zoo hyperparameters in the learner: read from files and overrides with the shared rules, typed,
and turned into SB3's keyword arguments."""

from pathlib import Path

import pytest
import torch.nn as nn
from steady_learner.common import params as learner_params
from steady_learner.common.params import ParamsError, load_given, load_params, sb3_kwargs, sb3_policy_kwargs
from steady_shared.params import sac as hyperparams
from steady_shared.params.sac import SACParams
from steady_shared.protocol.codec import encode
from steady_shared.protocol.messages import LearnerStatus

ROOT = Path(__file__).resolve().parents[3]


def test_zoo_entry_with_schedule_policy_kwargs_and_episodic_train_freq() -> None:
    params = SACParams.from_zoo(
        {
            "policy": "MlpPolicy",
            "n_timesteps": 1e6,
            "learning_rate": "lin_7.3e-4",
            "train_freq": [1, "episode"],
            "gradient_steps": -1,
            "ent_coef": "auto_0.1",
            "policy_kwargs": (
                "dict(log_std_init=-3, net_arch=[400, 300], activation_fn=nn.ReLU, use_expln=True)"
            ),
        }
    )
    kwargs = sb3_kwargs(params)
    assert kwargs["learning_rate"](0.5) == pytest.approx(0.5 * 7.3e-4)
    assert kwargs["train_freq"] == (1, "episode")
    assert kwargs["policy_kwargs"] == {
        "log_std_init": -3.0,
        "net_arch": [400, 300],
        "activation_fn": nn.ReLU,
        "use_expln": True,
    }
    assert params.n_timesteps == 1_000_000 and type(params.n_timesteps) is int


def test_every_accepted_activation_has_its_torch_class() -> None:
    assert set(learner_params.ACTIVATIONS) == set(hyperparams.ACTIVATIONS)


@pytest.mark.parametrize(
    ("raw", "named"),
    [
        ({"learning_rat": 1e-3}, "learning_rat"),
        ({"normalize": "yes"}, "normalize"),
        ({"n_envs": 4}, "n_envs"),
        ({"env_wrapper": "x"}, "env_wrapper"),
        ({"policy": "CnnPolicy"}, "policy"),
        ({"tau": 0}, "tau"),
        ({"batch_size": 0}, "batch_size"),
        ({"batch_size": 64.5}, "batch_size"),
        ({"learning_rate": True}, "learning_rate"),
        ({"policy_kwargs": "__import__('os').system('true')"}, "policy_kwargs"),
    ],
)
def test_bad_hyperparameters_are_refused_by_name(raw: dict[str, object], named: str) -> None:
    with pytest.raises(ParamsError, match=named):
        SACParams.from_zoo(raw)


def test_load_params_picks_the_env_entry_and_applies_overrides(tmp_path: Path) -> None:
    path = tmp_path / "sac.yml"
    path.write_text(
        "Pendulum-v1:\n  n_timesteps: !!float 2e4\n  learning_rate: !!float 1e-3\nOther-v0:\n  tau: 0.5\n"
    )
    params = load_params(
        str(path),
        ["batch_size=64", "policy_kwargs=dict(net_arch=[16])", "buffer_size=1e5"],
        env_id="Pendulum-v1",
    )
    assert (params.n_timesteps, params.learning_rate, params.batch_size, params.buffer_size) == (
        20000,
        1e-3,
        64,
        100_000,
    )
    assert type(params.buffer_size) is int
    assert sb3_policy_kwargs(params.policy_kwargs) == {"net_arch": [16]}
    assert load_given(str(path), ["use_sde=false"], env_id="Other-v0") == {"tau": 0.5, "use_sde": False}
    with pytest.raises(ParamsError, match="key=value"):
        load_params(None, ["batch_size"])


def test_a_zoo_file_without_the_entry_lists_its_entries(tmp_path: Path) -> None:
    path = tmp_path / "sac.yml"
    path.write_text("Pendulum-v1:\n  n_timesteps: 20000\nOther-v0:\n  tau: 0.5\n")
    with pytest.raises(ParamsError, match=r"no entry 'Missing-v0'.*Pendulum-v1, Other-v0"):
        load_params(str(path), [], env_id="Missing-v0")


@pytest.mark.parametrize("entry", ["HalfCheetahBulletEnv-v0", "Pendulum-demo", "AntBulletEnv-v0"])
def test_configs_sac_yml_gives_a_status_message_that_encodes(entry: str) -> None:
    """Item 8: `n_timesteps: !!float 1e6` used to stay a float and the learner's first status message
    raised `learner_status.total_timesteps: expected int, got float`."""
    params = load_params(str(ROOT / "configs" / "sac.yml"), [], env_id=entry)
    encode(
        LearnerStatus(
            run_id="r",
            seq=0,
            num_timesteps=0,
            total_timesteps=params.n_timesteps,
            n_updates=0,
            weights_version=-1,
            episodes=0,
            counters={},
            metrics={},
        )
    )


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["-p", "use_sde=false", "--exploration", "gsde"], "use_sde: false disagrees"),
        (["-p", "sde_sample_freq=4", "--exploration", "gsde", "-e", "sample_freq=8"], "sde_sample_freq: 4"),
        (["-p", "n_timesteps=1500.5"], "n_timesteps: expected an integer, got 1500.5"),
    ],
)
def test_steady_learner_refuses_what_the_api_refuses(
    argv: list[str], words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from steady_learner.main import main

    with pytest.raises(SystemExit) as exited:
        main(["--run-id", "r", "--run-dir", str(tmp_path), *argv])
    assert exited.value.code == 2 and words in capsys.readouterr().err
