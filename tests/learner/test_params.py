"""RL Zoo hyperparameters: accepted as the Zoo writes them, refused by name otherwise."""

from pathlib import Path

import pytest
import torch.nn as nn
from steady_learner.params import ParamsError, SACParams, load_params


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
    kwargs = params.sb3_kwargs()
    assert kwargs["learning_rate"](0.5) == pytest.approx(0.5 * 7.3e-4)
    assert kwargs["train_freq"] == (1, "episode")
    assert kwargs["policy_kwargs"] == {
        "log_std_init": -3.0,
        "net_arch": [400, 300],
        "activation_fn": nn.ReLU,
        "use_expln": True,
    }
    assert params.updates_per_step() == 1.0


@pytest.mark.parametrize(
    ("train_freq", "gradient_steps", "expected"), [(1, 1, 1.0), (8, 8, 1.0), (4, 1, 0.25), (2, -1, 1.0)]
)
def test_updates_per_step(train_freq: int, gradient_steps: int, expected: float) -> None:
    params = SACParams.from_zoo({"train_freq": train_freq, "gradient_steps": gradient_steps})
    assert params.updates_per_step() == expected


@pytest.mark.parametrize(
    ("raw", "named"),
    [
        ({"learning_rat": 1e-3}, "learning_rat"),
        ({"normalize": True}, "normalize"),
        ({"env_wrapper": "x"}, "env_wrapper"),
        ({"policy": "CnnPolicy"}, "policy"),
        ({"tau": 0}, "tau"),
        ({"gamma": 1.5}, "gamma"),
        ({"batch_size": 0}, "batch_size"),
        ({"learning_rate": "cos_1e-3"}, "learning_rate"),
        ({"learning_rate": True}, "learning_rate"),
        ({"train_freq": [1, "week"]}, "train_freq"),
        ({"gradient_steps": 0}, "gradient_steps"),
        ({"ent_coef": "manual"}, "ent_coef"),
        ({"use_sde": "yes"}, "use_sde"),
        ({"sde_sample_freq": 0}, "sde_sample_freq"),
        ({"policy_kwargs": "dict(net_arch=[64, -1])"}, "net_arch"),
        ({"policy_kwargs": "dict(optimizer_class=th.optim.SGD)"}, "policy_kwargs"),
        ({"policy_kwargs": "dict(activation_fn=nn.Softsign)"}, "activation_fn"),
        ({"policy_kwargs": "__import__('os').system('true')"}, "policy_kwargs"),
        ({"policy_kwargs": "dict(squash_output=True)"}, "squash_output"),
        ({"policy_kwargs": "dict(full_std=False)"}, "full_std"),
    ],
)
def test_bad_hyperparameters_are_refused_by_name(raw: dict[str, object], named: str) -> None:
    with pytest.raises(ParamsError, match=named):
        SACParams.from_zoo(raw)


def test_load_params_picks_the_env_entry_and_applies_overrides(tmp_path: Path) -> None:
    path = tmp_path / "sac.yml"
    path.write_text(
        "Pendulum-v1:\n  n_timesteps: 20000\n  learning_rate: !!float 1e-3\nOther-v0:\n  tau: 0.5\n"
    )
    params = load_params(
        str(path), ["batch_size=64", "policy_kwargs=dict(net_arch=[16])"], env_id="Pendulum-v1"
    )
    assert (params.n_timesteps, params.learning_rate, params.batch_size) == (20000, 1e-3, 64)
    assert params.sb3_policy_kwargs() == {"net_arch": [16]}
    with pytest.raises(ParamsError, match="key=value"):
        load_params(None, ["batch_size"])


def test_a_zoo_file_without_the_entry_lists_its_entries(tmp_path: Path) -> None:
    path = tmp_path / "sac.yml"
    path.write_text("Pendulum-v1:\n  n_timesteps: 20000\nOther-v0:\n  tau: 0.5\n")
    with pytest.raises(ParamsError, match=r"no entry 'Missing-v0'.*Pendulum-v1, Other-v0"):
        load_params(str(path), [], env_id="Missing-v0")
