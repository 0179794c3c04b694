"""`steady-router`: a Zenoh router for deployments with several machines (and for compose).

zenoh-python opens a session in router mode, which routes like `zenohd`, so robots and learner need
only this package. Robots and learner then connect to it in client or peer mode.
"""

from __future__ import annotations

import argparse
import logging
import os

import zenoh

from steady_shared.signals import stop_event
from steady_shared.zenoh.session import ZenohSettings, warn_if_exposed

log = logging.getLogger("steady_router")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="steady-router", description=__doc__.splitlines()[0] if __doc__ else ""
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Endpoint to listen on (default tcp/0.0.0.0:7447).",
    )
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Another router to connect to (repeatable): routers meshed across sites or machines.",
    )
    parser.add_argument("--config", default=None, metavar="FILE", help="A json5 Zenoh config (TLS, ACL...).")
    parser.add_argument(
        "--security",
        default=os.environ.get("STEADY_ZENOH_SECURITY") or None,
        metavar="DIR",
        help="Security folder (ca.pem, cert.pem, key.pem, users.txt; see steady-certs): TLS only, "
        "user/password login and Steady's access control (default $STEADY_ZENOH_SECURITY).",
    )
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s router %(levelname)s %(message)s")
    try:
        settings = ZenohSettings(
            mode="router",
            listen=tuple(args.listen or ["tcp/0.0.0.0:7447"]),
            connect=tuple(args.connect),
            config_file=args.config,
            security=args.security,
        )
        config = settings.to_config()  # checks the security folder before anything opens
    except ValueError as error:
        parser.error(str(error))
    stop = stop_event()
    zenoh.init_log_from_env_or("warn")
    warn_if_exposed(settings)
    session = zenoh.open(config)
    try:
        log.info(
            "routing on %s%s%s",
            ", ".join(settings.endpoints(settings.listen)),
            f", connected to {', '.join(settings.endpoints(settings.connect))}" if settings.connect else "",
            f" (secured by {args.security})" if args.security else "",
        )
        stop.wait()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
