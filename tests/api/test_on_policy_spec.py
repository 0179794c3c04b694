"""PPO and A2C run specs: the RL Zoo's entries accepted as the Zoo writes them, bad values refused naming
the key, `n_envs` as the run's workers, the on-policy learner options, and command lines that
steady-learner and steady-actor parse back to the spec's values."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError
from steady_actor.main import build_parser as actor_parser
from steady_api.executor import learner_argv
from steady_api.routers.workers import actor_argv, run_slot_seed, slot_seed
from steady_api.settings import ApiSettings
from steady_api.spec import PPOHyperparams, RunSpec
from steady_learner.common.params import load_params_for
from steady_learner.main import build_algorithm
from steady_learner.settings import build_parser, settings_from_args
from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.params.zoo_file import load_entry


def zoo_entry(algo: str, env_id: str) -> dict[str, Any]:
    """The entry of the installed rl_zoo3 wheel's hyperparams/{algo}.yml, found without importing it."""
    found = importlib.util.find_spec("rl_zoo3")
    if found is None or not found.submodule_search_locations:
        pytest.skip("rl_zoo3 is not installed (make setup installs it)")
    path = Path(next(iter(found.submodule_search_locations))) / "hyperparams" / f"{algo}.yml"
    return load_entry(path, env_id)


def spec_of(**fields: Any) -> RunSpec:
    return RunSpec.model_validate({"name": "x", "env": "Pendulum-v1", **fields})


def errors(**fields: Any) -> list[tuple[str, str]]:
    with pytest.raises(ValidationError) as caught:
        spec_of(**fields)
    return [(".".join(map(str, e["loc"])), e["msg"]) for e in caught.value.errors()]


@pytest.mark.parametrize("algo", ["ppo", "a2c"])
def test_the_zoos_pendulum_entry_is_accepted_as_the_zoo_writes_it(algo: str) -> None:
    entry = zoo_entry(algo, "Pendulum-v1")
    budget = entry.pop("n_timesteps")  # the run's total_timesteps
    spec = spec_of(algorithm=algo, hyperparams=entry, total_timesteps=int(budget))
    assert spec.workers == entry["n_envs"]  # 4 for PPO, 8 for A2C: n_envs is the number of workers
    params = (PPOParams if algo == "ppo" else A2CParams).from_zoo(spec.hyperparams.given())
    assert params.n_envs == spec.workers and params.use_sde is True
    assert RunSpec.from_stored(spec.stored()) == spec  # stored and read back unchanged


def test_n_envs_and_workers_are_one_number() -> None:
    assert spec_of(algorithm="ppo", workers=3).workers == 3
    assert spec_of(algorithm="ppo", workers=3, hyperparams={"n_envs": 3}).workers == 3
    assert (
        "hyperparams.n_envs",
        "4 disagrees with workers 2: n_envs is the number of workers, give one",
    ) in (errors(algorithm="ppo", workers=2, hyperparams={"n_envs": 4}))
    assert [loc for loc, _ in errors(algorithm="ppo", hyperparams={"n_envs": 300})] == ["hyperparams.n_envs"]
    # SAC keeps refusing it: each actor steps one environment
    assert any(
        loc == "hyperparams.n_envs" and "add actors" in msg for loc, msg in errors(hyperparams={"n_envs": 4})
    )


@pytest.mark.parametrize(
    ("fields", "loc", "words"),
    [
        ({"hyperparams": {"tau": 0.005}}, "hyperparams.tau", "unknown PPO hyperparameter 'tau'"),
        ({"hyperparams": {"n_steps": 0}}, "hyperparams.n_steps", "must be 1..1000000, got 0"),
        ({"hyperparams": {"n_steps": 1024.5}}, "hyperparams.n_steps", "integer"),
        ({"hyperparams": {"clip_range": "wide"}}, "hyperparams.clip_range", "lin_"),
        ({"hyperparams": {"gae_lambda": 1.5}}, "hyperparams.gae_lambda", "[0, 1]"),
        ({"hyperparams": {"batch_size": 1}}, "hyperparams.batch_size", "normalize_advantage"),
        ({"hyperparams": {"rollout_buffer_class": "X"}}, "hyperparams.rollout_buffer_class", "RolloutBuffer"),
        ({"hyperparams": {"n_timesteps": 1000}}, "hyperparams.n_timesteps", "total_timesteps"),
        (
            {"hyperparams": {"policy_kwargs": {"squash_output": True}}, "exploration": {"name": "gaussian"}},
            "hyperparams.policy_kwargs",
            "squash_output needs use_sde",
        ),
        ({"hyperparams": {"use_sde": False}, "exploration": {"name": "gsde"}}, "exploration", "use_sde"),
        ({"exploration": {"name": "ou"}}, "exploration", "gsde (use_sde true"),
        ({"train_mode": "episodic"}, "train_mode", "sac setting"),
        ({"sync_at_reset": True}, "sync_at_reset", "sac setting"),
        ({"workers": 2, "min_workers": 3}, "min_workers", "more than the run's 2 worker(s)"),
        ({"min_workers": 0}, "min_workers", "greater than or equal to 1"),
        ({"rollout_timeout_s": -1.0}, "rollout_timeout_s", "greater than or equal to 0"),
        ({"rollout_timeout_s": "30"}, "rollout_timeout_s", "number"),
        ({"barrier": "spin"}, "barrier", "'hold' or 'discard'"),
    ],
)
def test_bad_ppo_specs_are_refused_naming_the_field(fields: dict[str, Any], loc: str, words: str) -> None:
    found = errors(algorithm="ppo", **fields)
    assert any(where == loc and words in msg for where, msg in found), found


def test_a2c_has_its_own_keys() -> None:
    assert spec_of(algorithm="a2c", hyperparams={"use_rms_prop": False, "rms_prop_eps": 1e-4}).workers == 1
    found = errors(algorithm="a2c", hyperparams={"n_epochs": 10})
    assert found[0][0] == "hyperparams.n_epochs" and "unknown A2C hyperparameter" in found[0][1]


@pytest.mark.parametrize("name", ["rollout_timeout_s", "min_workers", "barrier"])
def test_on_policy_options_are_refused_for_sac(name: str) -> None:
    value = {"rollout_timeout_s": 5.0, "min_workers": 1, "barrier": "hold"}[name]
    assert errors(**{name: value}) == [
        (name, f"Value error, only a ppo or a2c run has {name} (this run trains sac)")
    ]


def test_the_schema_documents_every_ppo_key() -> None:
    fields = PPOHyperparams.model_fields
    assert set(PPOParams.known_keys()) <= set(fields)
    assert "n_envs" in fields and "number of parallel workers" in (fields["n_envs"].description or "")
    schema = RunSpec.model_json_schema()
    refs = {item.get("$ref", "") for item in schema["properties"]["hyperparams"]["anyOf"]}
    names = {ref.rsplit("/", 1)[-1] for ref in refs}
    assert names == {"SACHyperparams", "TD3Hyperparams", "PPOHyperparams", "A2CHyperparams"}


def test_shared_noise_gives_every_slot_one_seed() -> None:
    distinct = spec_of(algorithm="ppo", workers=4, seed=9)
    shared = spec_of(algorithm="ppo", workers=4, seed=9, shared_noise=True)
    assert [run_slot_seed(distinct, s) for s in range(4)] == [slot_seed(9, s) for s in range(4)]
    assert len({run_slot_seed(distinct, s) for s in range(4)}) == 4
    assert {run_slot_seed(shared, s) for s in range(4)} == {slot_seed(9, 0)}


def test_learner_command_line_of_a_ppo_run_parses_back(tmp_path: Path) -> None:
    entry = zoo_entry("ppo", "Pendulum-v1")
    entry.pop("n_timesteps")
    spec = spec_of(
        algorithm="ppo",
        hyperparams={**entry, "policy_kwargs": {"net_arch": {"pi": [16], "vf": [16]}}},
        total_timesteps=4096,
        rollout_timeout_s=2.5,
        min_workers=3,
        seed=5,
    )
    argv = learner_argv("run-1", spec, tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
    settings = settings_from_args(build_parser().parse_args(argv))
    assert (settings.algorithm, settings.rollout_timeout_s, settings.min_workers, settings.seed) == (
        "ppo",
        2.5,
        3,
        5,
    )
    args = build_parser().parse_args(argv)
    params = load_params_for("ppo", args.hyperparams, args.param, env_id=args.env_id)
    assert isinstance(params, PPOParams)
    assert (params.n_envs, params.n_steps, params.sde_sample_freq, params.n_timesteps) == (4, 1024, 4, 4096)
    assert params.use_sde is True and params.learning_rate == 1e-3 and params.gamma == 0.9


def test_learner_gets_n_envs_and_use_sde_from_the_run(tmp_path: Path) -> None:
    """Left out, n_envs is the run's workers and use_sde what the exploration strategy means."""
    for exploration, use_sde in (("gsde", True), ("gaussian", False)):
        spec = spec_of(algorithm="a2c", workers=3, exploration={"name": exploration})
        argv = learner_argv("run-2", spec, tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
        args = build_parser().parse_args(argv)
        settings = settings_from_args(args)
        assert (settings.algorithm, settings.rollout_timeout_s, settings.min_workers) == ("a2c", 30.0, 1)
        params = load_params_for("a2c", args.hyperparams, args.param, env_id=args.env_id)
        assert (params.n_envs, params.use_sde) == (3, use_sde)
    spec = spec_of(algorithm="ppo", exploration={"name": "gsde", "params": {"sample_freq": 8}})
    args = build_parser().parse_args(
        learner_argv("r", spec, tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
    )
    assert load_params_for("ppo", args.hyperparams, args.param).sde_sample_freq == 8
    assert build_algorithm(settings_from_args(args), args.hyperparams, args.param, None)[1].sample_freq == 8
    sac = learner_argv("run-3", spec_of(), tmp_path, "tcp/127.0.0.1:7000", [], ApiSettings())
    assert "--algo" not in sac and "--rollout-timeout-s" not in sac


def test_actor_command_line_carries_the_barrier() -> None:
    from steady_api import models
    from steady_api.schemas import ZenohEndpoints

    spec = spec_of(algorithm="ppo", workers=2, barrier="discard")
    run = models.Run(id="run-4")
    worker = models.Worker(actor_id="worker-1", slot=1, noise_seed=run_slot_seed(spec, 1))
    argv = actor_argv(run, spec, worker, ZenohEndpoints(mode="peer", connect=[], listen=[]))
    args = actor_parser().parse_args(argv)
    assert (args.barrier, args.noise_seed) == ("discard", slot_seed(0, 1))
    default = actor_argv(
        run, spec_of(algorithm="ppo"), worker, ZenohEndpoints(mode="peer", connect=[], listen=[])
    )
    assert actor_parser().parse_args(default).barrier == "hold"
