"""How many training actors a local run starts."""

from __future__ import annotations

import argparse

from steady_shared.params.on_policy import OnPolicyParams
from steady_shared.params.run import LOCAL_WORKERS
from steady_shared.params.sac import ZooParams

DEFAULT_ACTORS = LOCAL_WORKERS
"""Actors of a SAC run without --actors (steady_shared.params.run, where --actors is declared)."""


def worker_count(args: argparse.Namespace, params: ZooParams) -> tuple[int, str]:
    """How many training actors to start, and why: --actors, else (ppo/a2c) the hyperparameters'
    n_envs, else DEFAULT_ACTORS."""
    if args.actors is not None:
        return args.actors, "--actors"
    if isinstance(params, OnPolicyParams):
        return params.n_envs, "n_envs of the hyperparameters"
    return DEFAULT_ACTORS, "the default"
