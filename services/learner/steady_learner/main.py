"""`steady-learner`: run one learner until its budget is trained or it is interrupted."""

from __future__ import annotations

import logging
import sys

from steady_shared.signals import on_stop_signals

from .params import ParamsError, load_params
from .service import Learner
from .settings import build_parser, settings_from_args


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s learner %(levelname)s %(message)s")
    try:
        settings = settings_from_args(args)
        params = load_params(args.hyperparams, args.param, env_id=args.env_id)
    except (ParamsError, ValueError) as error:
        parser.error(str(error))
    learner = Learner(settings, params)

    on_stop_signals(learner.stop)
    summary = learner.run()
    print(f"learner done: {summary.num_timesteps} steps, checkpoint {summary.checkpoint}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
