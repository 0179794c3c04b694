"""`steady-learner`: run one learner until its budget is trained or it is interrupted."""

from __future__ import annotations

import logging
import sys
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from steady_shared.exploration.strategies import Exploration
from steady_shared.params.on_policy import A2CParams, PPOParams
from steady_shared.params.run import ON_POLICY
from steady_shared.params.sac import SACParams, check_exploration
from steady_shared.params.td3 import TD3Params, check_td3_exploration
from steady_shared.signals import on_stop_signals

from steady_learner.algorithm import Algorithm
from steady_learner.common.params import ParamsError, load_given, load_params_for
from steady_learner.demos import demo_spaces
from steady_learner.on_policy.algorithm import OnPolicyAlgorithm
from steady_learner.sac.algorithm import SACAlgorithm
from steady_learner.service import Learner
from steady_learner.settings import LearnerSettings, build_parser, settings_from_args
from steady_learner.td3.algorithm import TD3Algorithm

log = logging.getLogger(__name__)


def run_exploration(
    settings: LearnerSettings, params: SACParams, given: Mapping[str, Any] | None = None
) -> Exploration:
    """The run's strategy: the flag, or what the hyperparameters imply (use_sde: gsde, else gaussian).
    A `use_sde` among the `given` hyperparameters must agree with the strategy (HyperparamError)."""
    name = settings.exploration or ("gsde" if params.use_sde else "gaussian")
    if settings.exploration is None:
        log.info(
            "exploration %s: the hyperparameters' use_sde is %s%s",
            name,
            str(params.use_sde).lower(),
            "" if "use_sde" in (given or {}) else " (SB3's default)",
        )
    strategy = Exploration.parse(name, settings.exploration_params, sde_sample_freq=params.sde_sample_freq)
    check_exploration(given or {}, strategy, settings.exploration_params)
    resampled = params.sb3_resampling(strategy)
    if resampled is not strategy:
        log.info(
            "%s redraws its matrix every %d steps: sample_freq -1 is every rollout start, as in SB3, "
            "and a rollout is train_freq=%d steps",
            name,
            resampled.sample_freq,
            resampled.sample_freq,
        )
    return resampled


def on_policy_algorithm(
    settings: LearnerSettings, hyperparams: str | None, overrides: list[str], env_id: str | None
) -> tuple[Algorithm, Exploration]:
    """PPO or A2C: gSDE when the hyperparameters say use_sde, else their Gaussian; no other strategy."""
    params = load_params_for(settings.algorithm, hyperparams, overrides, env_id=env_id)
    assert isinstance(params, PPOParams | A2CParams)
    implied = "gsde" if params.use_sde else "gaussian"
    if settings.exploration not in (None, implied):
        raise ValueError(
            f"--exploration {settings.exploration}: {settings.algorithm} explores with its policy's own "
            f"distribution, here {implied} (set use_sde in the hyperparameters to choose)"
        )
    exploration = Exploration.parse(
        implied, settings.exploration_params, sde_sample_freq=params.sde_sample_freq
    )
    if "sample_freq" in exploration.params and exploration.sample_freq != params.sde_sample_freq:
        raise ValueError(
            f"exploration parameter sample_freq={exploration.sample_freq} disagrees with the "
            f"hyperparameters' sde_sample_freq ({params.sde_sample_freq}): {settings.algorithm} resamples "
            "as sde_sample_freq says, so set that one"
        )
    return OnPolicyAlgorithm(settings, params, exploration), exploration


def td3_algorithm(
    settings: LearnerSettings, hyperparams: str | None, overrides: list[str], env_id: str | None
) -> tuple[Algorithm, Exploration]:
    """TD3: without --exploration, what the hyperparameters imply (use_sde: gsde, noise_type: normal or
    ou with noise_std, else none as SB3); a chosen strategy must agree with them, and gsde trains the
    paper's TD3 + gSDE whether or not use_sde was given."""
    given = load_given(hyperparams, overrides, env_id=env_id, algorithm="td3")
    params = load_params_for("td3", hyperparams, overrides, env_id=env_id)
    assert isinstance(params, TD3Params)
    if settings.exploration is None:
        strategy = params.implied_exploration()
        if settings.exploration_params:
            strategy = Exploration.parse(
                strategy.name,
                {**strategy.params, **settings.exploration_params},
                sde_sample_freq=params.sde_sample_freq,
            )
        log.info("exploration %s: what the TD3 hyperparameters imply (use_sde, noise_type)", strategy.name)
    else:
        strategy = Exploration.parse(
            settings.exploration, settings.exploration_params, sde_sample_freq=params.sde_sample_freq
        )
    check_td3_exploration(params, given, strategy)
    if params.use_sde != (strategy.name == "gsde"):
        params = replace(params, use_sde=strategy.name == "gsde")
        params.check()
    strategy = params.sb3_resampling(strategy)
    return TD3Algorithm(settings, params, strategy), strategy


def build_algorithm(
    settings: LearnerSettings, hyperparams: str | None, overrides: list[str], env_id: str | None
) -> tuple[Algorithm, Exploration]:
    """The run's algorithm (`--algo`) with its hyperparameters and exploration strategy; raises
    ParamsError or ValueError with the reason when they do not fit."""
    if settings.algorithm in ON_POLICY:
        return on_policy_algorithm(settings, hyperparams, overrides, env_id)
    if settings.algorithm == "td3":
        return td3_algorithm(settings, hyperparams, overrides, env_id)
    given = load_given(hyperparams, overrides, env_id=env_id)
    params = SACParams.from_zoo(given)
    exploration = run_exploration(settings, params, given)
    return SACAlgorithm(settings, params, exploration), exploration


def with_demo_spaces(settings: LearnerSettings) -> LearnerSettings:
    """`settings` whose spaces are the demonstrations' when it declares none (ValueError: the
    dataset cannot be read, or its spaces are not the declared ones)."""
    if settings.demos is None:
        return settings
    spaces = demo_spaces(settings.demos)
    if settings.spaces is None:
        log.info("the run's spaces are those of its demonstrations %s", settings.demos)
        return replace(settings, spaces=spaces)
    if spaces != settings.spaces:
        raise ValueError(f"--demos {settings.demos}: its spaces are not the ones --spaces declares")
    return settings


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s learner %(levelname)s %(message)s")
    try:
        settings = with_demo_spaces(settings_from_args(args))
        algorithm, exploration = build_algorithm(settings, args.hyperparams, args.param, args.env_id)
    except (ParamsError, ValueError) as error:
        parser.error(str(error))
    learner = Learner(settings, algorithm, exploration)

    on_stop_signals(learner.stop)
    summary = learner.run()
    print(f"learner done: {summary.num_timesteps} steps, checkpoint {summary.checkpoint}", flush=True)
    if summary.failure:
        print(f"learner failed: {summary.failure}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
