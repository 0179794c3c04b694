"""`steady`: drive a Steady api from the shell (runs, workers, checkpoints, metrics, events).

The api URL comes from --api-url or STEADY_API_URL, the bearer token from --token or STEADY_TOKEN; both
may stand before or after the command. Exit codes: 0 done, 1 the server refused (its reason is printed,
field by field for validation errors), 2 bad usage, an unreadable spec file or a hyperparameter that
the shared rules (steady_shared.params.sac) refuse, 3 the api could not be reached.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

from steady_shared.params.run import add_run_arguments, options_for, run_values
from steady_shared.policy_file import SUFFIX, PolicyFile

from steady_cli.client import DEFAULT_API_URL, ApiClient, ApiError, ApiUnreachable
from steady_cli.download_bar import ProgressBar
from steady_cli.run_request import SpecError, build_spec
from steady_cli.tables import Column, format_fields, format_table, show, show_bytes, show_time

EXIT_OK, EXIT_REFUSED, EXIT_USAGE, EXIT_UNREACHABLE = 0, 1, 2, 3
TRANSITIONS = ("start", "pause", "resume", "stop", "estop")
STATES = ("created", "running", "paused", "stopping", "finished", "failed")

Handler = Callable[[ApiClient, argparse.Namespace], int]


def _run_path(run: str, *rest: str) -> str:
    return "/".join(["/runs", quote(str(run), safe=""), *rest])


def _out(args: argparse.Namespace, data: Any, text: Callable[[], str]) -> None:
    """Print ``data`` as JSON with --json, else the human form."""
    print(json.dumps(data, indent=2, sort_keys=True) if args.json else text())


def _steps(run: dict[str, Any]) -> str:
    done = run.get("num_timesteps")
    total = (run.get("spec") or {}).get("total_timesteps")
    if isinstance(done, int) and isinstance(total, int) and total > 0:
        return f"{done}/{total} ({done / total:.0%})"
    return show(done)


RUN_COLUMNS = (
    Column("id", "ID"),
    Column("name", "NAME"),
    Column("state", "STATE"),
    Column("env", "ENV"),
    Column("workers", "WORKERS", numeric=True),
    Column("steps", "STEPS", numeric=True),
    Column("episodes", "EPISODES", numeric=True),
    Column("n_updates", "UPDATES", numeric=True),
    Column("created_at", "CREATED", show_time),
)


def _run_row(run: dict[str, Any]) -> dict[str, Any]:
    spec = run.get("spec") or {}
    return {**run, "env": spec.get("env"), "workers": spec.get("workers"), "steps": _steps(run)}


def _run_text(run: dict[str, Any]) -> str:
    spec = run.get("spec") or {}
    exploration = spec.get("exploration") or {}
    pairs = [
        ("id", show(run.get("id"))),
        ("name", show(run.get("name"))),
        ("state", show(run.get("state"))),
        ("env", show(spec.get("env"))),
        ("algorithm", show(spec.get("algorithm"))),
        ("exploration", show(exploration.get("name"))),
        ("workers", show(spec.get("workers"))),
        ("seed", show(spec.get("seed"))),
        ("steps", _steps(run)),
        ("updates", show(run.get("n_updates"))),
        ("episodes", show(run.get("episodes"))),
        ("weights", show(run.get("weights_version"))),
        ("created", show_time(run.get("created_at"))),
        ("started", show_time(run.get("started_at"))),
        ("finished", show_time(run.get("finished_at"))),
    ]
    if run.get("estopped"):
        pairs.append(("emergency stop", "yes"))
    for key, label in (("stop_reason", "stop reason"), ("error", "error")):
        if run.get(key):
            pairs.append((label, show(run[key])))
    return format_fields(pairs + update_pairs(run))


UPDATE_NAMES = (
    "rollout/rounds",
    "rollout/stragglers",
    "rollout/stale",
    "rollout/incomplete",
    "rollout/oversized",
    "rollout/surplus",
    "rollout/refused",
    "rollout/last_round_workers",
    "rollout/last_round_stragglers",
    "rollout/last_round_wait_s",
    "train/approx_kl",
    "train/clip_fraction",
    "train/explained_variance",
    "train/std",
    "train/policy_gradient_loss",
    "train/policy_loss",
    "train/value_loss",
    "train/entropy_loss",
    "train/loss",
)
"""A PPO/A2C learner's round counters and the metrics of its last update that `runs get` shows."""


def update_pairs(run: dict[str, Any]) -> list[tuple[str, str]]:
    """Those of UPDATE_NAMES the learner reported (a counter, else a metric), as `runs get` lines."""
    metrics = run.get("metrics") or {}
    counters = run.get("counters") or {}
    return [
        (name, show(counters[name] if name in counters else metrics[name]))
        for name in UPDATE_NAMES
        if name in counters or name in metrics
    ]


# -- runs ------------------------------------------------------------------------------------------
def create_spec(args: argparse.Namespace) -> dict[str, Any]:
    """The body of `runs create`: the spec file merged with the flags (SpecError naming a bad one).
    The run options' flags (steady_shared.params.run) are None when not given: the file's value stands."""
    values = run_values(args, "cli")
    top = {str(o.api): values[o.name] for o in options_for("cli") if "." not in str(o.api)}
    return build_spec(
        args.spec,
        scalars={"name": args.name, "env": args.env, **top},
        hyperparams=args.param,
        env_kwargs=args.env_kwarg,
        exploration=args.exploration,
        exploration_params=args.exploration_param,
        nested={str(o.api): values[o.name] for o in options_for("cli") if "." in str(o.api)},
    )


def cmd_runs_create(api: ApiClient, args: argparse.Namespace) -> int:
    try:
        spec = create_spec(args)
    except SpecError as exc:
        print(f"steady: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    run = api.post("/runs", spec)
    if args.start:
        run = api.post(_run_path(run["id"], "start"))
    _out(args, run, lambda: _run_text(run))
    return EXIT_OK


def cmd_runs_list(api: ApiClient, args: argparse.Namespace) -> int:
    page = api.get("/runs", state=args.state, env=args.env, limit=args.limit, offset=args.offset)
    items = page.get("items", []) if isinstance(page, dict) else page

    def text() -> str:
        table = format_table([_run_row(run) for run in items], RUN_COLUMNS)
        total = page.get("total") if isinstance(page, dict) else None
        if isinstance(total, int) and total > len(items):
            offset = page.get("offset") or 0
            table += f"\n({len(items)} of {total} runs shown from offset {offset}; use --limit/--offset)"
        return table

    _out(args, page, text)
    return EXIT_OK


def cmd_runs_get(api: ApiClient, args: argparse.Namespace) -> int:
    run = api.get(_run_path(args.run))
    _out(args, run, lambda: _run_text(run))
    return EXIT_OK


def cmd_runs_delete(api: ApiClient, args: argparse.Namespace) -> int:
    data = api.delete(_run_path(args.run))
    _out(args, data, lambda: f"run {args.run} deleted")
    return EXIT_OK


def cmd_runs_transition(api: ApiClient, args: argparse.Namespace) -> int:
    status = EXIT_OK
    results = []
    for run_id in args.runs:
        try:
            run = api.post(
                _run_path(run_id, args.transition), {"reason": args.reason} if args.reason else None
            )
        except ApiError as exc:
            if len(args.runs) == 1:
                raise
            _print_api_error(exc)
            status = EXIT_REFUSED
            continue
        results.append(run)
        if not args.json:
            print(f"run {run.get('id', run_id)}: {run.get('state')}")
    if args.json:
        print(json.dumps(results[0] if len(args.runs) == 1 else results, indent=2, sort_keys=True))
    return status


# -- workers, checkpoints, metrics, events ---------------------------------------------------------
WORKER_COLUMNS = (
    Column("slot", "SLOT", numeric=True),
    Column("actor_id", "ACTOR"),
    Column("role", "ROLE"),
    Column("online", "ONLINE"),
    Column("last_seen", "LAST SEEN", show_time),
    Column("steps", "STEPS", numeric=True),
    Column("episodes", "EPISODES", numeric=True),
    Column("weights_version", "VERSION", numeric=True),
    Column("last_return", "RETURN", numeric=True),
    Column("continuity_cost", "CONTINUITY", numeric=True),
    Column("rollouts", "ROLLOUTS", numeric=True),
    Column("stragglers", "STRAGGLERS", numeric=True),
    Column("stale", "STALE", numeric=True),
    Column("noise_seed", "NOISE SEED", numeric=True),
    Column("noise_resamples", "RESAMPLES", numeric=True),
)
ON_POLICY_WORKER_KEYS = ("rollouts", "stragglers", "stale")
"""Worker columns only a PPO/A2C learner reports: shown when some worker has a value."""


def worker_table(workers: list[dict[str, Any]]) -> str:
    """The workers as a table; the PPO/A2C rollout columns only when the learner reports them, the
    role (train or eval) only when the run has an evaluation actor."""
    evaluators = any(w.get("role") == "eval" for w in workers)
    shown = [
        column
        for column in WORKER_COLUMNS
        if (column.key not in ON_POLICY_WORKER_KEYS or any(w.get(column.key) is not None for w in workers))
        and (column.key != "role" or evaluators)
    ]
    return format_table(workers, shown)


CHECKPOINT_COLUMNS = (
    Column("name", "NAME"),
    Column("size", "SIZE", show_bytes, numeric=True),
    Column("num_timesteps", "STEPS", numeric=True),
    Column("created_at", "CREATED", show_time),
)


def cmd_workers(api: ApiClient, args: argparse.Namespace) -> int:
    workers = api.get(_run_path(args.run, "workers"))
    _out(args, workers, lambda: worker_table(workers) if workers else "no workers yet")
    return EXIT_OK


def _checkpoints(api: ApiClient, run: str) -> list[dict[str, Any]]:
    data = api.get(_run_path(run, "checkpoints"))
    return list(data.get("items", []) if isinstance(data, dict) else data)


def cmd_checkpoints_list(api: ApiClient, args: argparse.Namespace) -> int:
    items = _checkpoints(api, args.run)
    _out(args, items, lambda: format_table(items, CHECKPOINT_COLUMNS) if items else "no checkpoints yet")
    return EXIT_OK


def cmd_checkpoints_get(api: ApiClient, args: argparse.Namespace) -> int:
    name = args.name
    if name is None:
        items = _checkpoints(api, args.run)
        if not items:
            print(f"steady: error: run {args.run} has no checkpoints yet", file=sys.stderr)
            return EXIT_REFUSED
        newest = max(items, key=lambda c: (c.get("num_timesteps") or 0, str(c.get("created_at") or "")))
        name = str(newest["name"])
    dest: Path = args.output or Path(f"{args.run}-{Path(name).name}")
    if dest.is_dir():
        dest = dest / Path(name).name
    bar = ProgressBar(f"{name}", sys.stderr)
    size = api.download(
        _run_path(args.run, "checkpoints", quote(name, safe="")), dest, None if args.quiet else bar
    )
    if not args.quiet:
        bar.finish()
    _out(args, {"name": name, "path": str(dest), "size": size}, lambda: f"saved {show_bytes(size)} to {dest}")
    return EXIT_OK


def cmd_export(api: ApiClient, args: argparse.Namespace) -> int:
    """The run's deployable policy as one file: numpy (the .steady file `steady-actor --policy FILE
    --deterministic` runs) or onnx (converted here: steady_cli.onnx_export, needs `onnx`)."""
    query = "" if args.version is None else f"?version={args.version}"
    suffix = ".steady" if args.format == "numpy" else ".onnx"
    version = args.version if args.version is not None else "latest"
    dest: Path = args.output or Path(f"{args.run}-v{version}{suffix}")
    if args.format == "onnx":
        try:
            from steady_cli.onnx_export import to_onnx
        except ImportError:
            print("steady: error: --format onnx needs the onnx package (pip install onnx)", file=sys.stderr)
            return EXIT_USAGE
    with tempfile.TemporaryDirectory() as scratch:
        downloaded = Path(scratch) / f"policy{SUFFIX}"
        api.download(_run_path(args.run, "policy") + query, downloaded)
        policy = PolicyFile.read(downloaded)
        data = downloaded.read_bytes() if args.format == "numpy" else to_onnx(policy)
    dest.parent.mkdir(parents=True, exist_ok=True)
    dest.write_bytes(data)
    weights = policy.weights
    facts = {
        "path": str(dest),
        "format": args.format,
        "algorithm": policy.algorithm,
        "weights_version": weights.version,
        "num_timesteps": weights.num_timesteps,
        "observation_dim": policy.observation_space.shape[0],
        "action_dim": policy.action_space.shape[0],
        "size": len(data),
    }
    _out(
        args,
        facts,
        lambda: (
            f"saved the {policy.algorithm} policy of weights version {weights.version} "
            f"({weights.num_timesteps} steps trained) as {args.format} to {dest} ({show_bytes(len(data))})"
        ),
    )
    return EXIT_OK


def _summary(name: str, points: list[list[float]]) -> dict[str, Any]:
    values = [p[1] for p in points if len(p) >= 2 and isinstance(p[1], int | float)]
    last = points[-1] if points else [None, None]
    return {
        "name": name,
        "points": len(points),
        "last_step": last[0],
        "last": last[1],
        "min": min(values) if values else None,
        "max": max(values) if values else None,
    }


METRIC_COLUMNS = (
    Column("name", "METRIC"),
    Column("points", "POINTS", numeric=True),
    Column("last_step", "LAST STEP", numeric=True),
    Column("last", "LAST", numeric=True),
    Column("min", "MIN", numeric=True),
    Column("max", "MAX", numeric=True),
)


def cmd_metrics(api: ApiClient, args: argparse.Namespace) -> int:
    data = api.get(
        _run_path(args.run, "metrics"),
        names=args.names,
        since_step=args.since_step,
        max_points=args.max_points,
    )
    series: dict[str, list[list[float]]] = data.get("series", {}) if isinstance(data, dict) else {}

    def text() -> str:
        if not series:
            return "no metrics yet"
        if args.points:
            blocks = []
            for name, points in sorted(series.items()):
                rows = [{"step": p[0], "value": p[1]} for p in points]
                cols = (Column("step", "STEP", numeric=True), Column("value", name, numeric=True))
                blocks.append(format_table(rows, cols))
            return "\n\n".join(blocks)
        return format_table([_summary(n, p) for n, p in sorted(series.items())], METRIC_COLUMNS)

    _out(args, data, text)
    return EXIT_OK


EPISODE_COLUMNS = (
    Column("actor_id", "ACTOR"),
    Column("episode", "EPISODE", numeric=True),
    Column("run_step", "STEP", numeric=True),
    Column("length", "LENGTH", numeric=True),
    Column("episode_return", "RETURN", numeric=True),
    Column("continuity_cost", "CONTINUITY", numeric=True),
    Column("deterministic", "EVAL"),
    Column("received_at", "RECEIVED", show_time),
)


def cmd_episodes(api: ApiClient, args: argparse.Namespace) -> int:
    page = api.get(
        _run_path(args.run, "episodes"),
        deterministic={"eval": "true", "train": "false"}.get(args.kind),
        actor_id=args.actor,
        order="desc",
        limit=args.last,
    )
    items = list(reversed(page.get("items", [])))

    def text() -> str:
        if not items:
            return "no episodes yet"
        total = page.get("total", len(items))
        return format_table(items, EPISODE_COLUMNS) + f"\n(last {len(items)} of {total} episodes)"

    _out(args, page, text)
    return EXIT_OK


OVER = ("finished", "failed")
"""Run states after which a run sends no more events."""


def cmd_events(api: ApiClient, args: argparse.Namespace) -> int:
    """Print the run's server-sent events as they arrive, until the run is over (or Ctrl-C). A run
    that is over already sends none: said at once, not waited for."""
    run = api.get(_run_path(args.run))
    if run.get("state") in OVER:
        print(
            f"run {args.run} is {run['state']}{' (emergency stop)' if run.get('estopped') else ''}: "
            f"it sends no more events (`steady runs get {args.run}` shows how it ended)",
            file=sys.stderr,
        )
        return EXIT_OK
    count = 0
    try:
        for event, data in api.events(_run_path(args.run, "events")):
            count += 1
            print(json.dumps({"event": event, "data": data}) if args.json else f"{event}: {data}", flush=True)
            if args.count and count >= args.count:
                break
            if event == "state" and isinstance(data, dict) and data.get("state") in OVER:
                break  # the run is over: no more events will come
    except KeyboardInterrupt:
        pass
    return EXIT_OK


def cmd_users_create(api: ApiClient, args: argparse.Namespace) -> int:
    body = {"name": args.name, "role": args.role, "run_id": args.run_id}
    if args.actor_id is not None:
        body["actor_id"] = args.actor_id
    if args.actor_pool is not None:
        body["actor_pool"] = [part.strip() for part in args.actor_pool.split(",")]
    user = api.post("/users", body)
    keys = ("id", "name", "role", "run_id", "actor_id", "actor_pool", "token")
    fields = [(k, show(user.get(k))) for k in keys]
    _out(args, user, lambda: format_fields(fields))
    return EXIT_OK


# -- parser ----------------------------------------------------------------------------------------
def _add_connection_options(parser: argparse.ArgumentParser, *, top: bool) -> None:
    """The shared options; on subcommands they default to SUPPRESS so a value given earlier survives."""

    def default(value: Any) -> Any:
        return value if top else argparse.SUPPRESS

    group = parser.add_argument_group("connection")
    group.add_argument(
        "--api-url",
        default=default(None),
        help=f"api root URL (default: $STEADY_API_URL or {DEFAULT_API_URL})",
    )
    group.add_argument("--token", default=default(None), help="bearer token (default: $STEADY_TOKEN)")
    group.add_argument(
        "--timeout", type=float, default=default(30.0), help="seconds to wait for an answer (default 30)"
    )
    group.add_argument("--json", action="store_true", default=default(False), help="print the raw JSON")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="steady", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    _add_connection_options(parser, top=True)
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def leaf(group: Any, name: str, handler: Handler, help: str) -> argparse.ArgumentParser:
        sub: argparse.ArgumentParser = group.add_parser(name, help=help, description=help)
        _add_connection_options(sub, top=False)
        sub.set_defaults(handler=handler)
        return sub

    runs = commands.add_parser("runs", help="create, list, inspect and drive runs")
    runs_cmds = runs.add_subparsers(dest="runs_command", required=True, metavar="ACTION")
    create = leaf(runs_cmds, "create", cmd_runs_create, "create a run from a spec file and/or flags")
    create.add_argument("spec", nargs="?", type=Path, help="YAML or JSON run spec (flags override it)")
    create.add_argument("--name")
    create.add_argument("--env", help="gymnasium id or module:factory")
    add_run_arguments(create, "cli")  # --algorithm, --workers, ...: unset keeps the spec file's
    create.add_argument(
        "-p", "--param", action="append", default=[], metavar="KEY=VALUE", help="hyperparameter"
    )
    create.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE")
    create.add_argument("--exploration", metavar="NAME", help="exploration strategy (e.g. gsde)")
    create.add_argument("--exploration-param", action="append", default=[], metavar="KEY=VALUE")
    create.add_argument("--start", action="store_true", help="start the run once created")

    listing = leaf(runs_cmds, "list", cmd_runs_list, "list runs (newest first)")
    listing.add_argument("--state", choices=STATES)
    listing.add_argument("--env")
    listing.add_argument("--limit", type=int)
    listing.add_argument("--offset", type=int)

    leaf(runs_cmds, "get", cmd_runs_get, "show one run").add_argument("run")
    leaf(runs_cmds, "delete", cmd_runs_delete, "delete a finished run").add_argument("run")
    verbs = {
        "start": "start",
        "pause": "pause",
        "resume": "resume",
        "stop": "stop gracefully (the learner checkpoints)",
        "estop": "EMERGENCY STOP: every actor holds a safe action and stops stepping",
    }
    for verb, text in verbs.items():
        sub = leaf(runs_cmds, verb, cmd_runs_transition, f"{text} (one or more runs)")
        sub.add_argument("runs", nargs="+", metavar="RUN")
        sub.add_argument("--reason", help="recorded with the run and sent to its actors")
        sub.set_defaults(transition=verb)

    leaf(commands, "workers", cmd_workers, "list a run's workers").add_argument("run")

    checkpoints = commands.add_parser("checkpoints", help="list or download a run's checkpoints")
    ck_cmds = checkpoints.add_subparsers(dest="checkpoints_command", required=True, metavar="ACTION")
    leaf(ck_cmds, "list", cmd_checkpoints_list, "list a run's checkpoints").add_argument("run")
    get = leaf(ck_cmds, "get", cmd_checkpoints_get, "download a checkpoint (default: the newest)")
    get.add_argument("run")
    get.add_argument("name", nargs="?")
    get.add_argument("-o", "--output", type=Path, help="file or folder to write (default: RUN-NAME)")
    get.add_argument("-q", "--quiet", action="store_true", help="no progress bar")

    export = leaf(commands, "export", cmd_export, "write a run's trained policy as one deployable file")
    export.add_argument("run")
    export.add_argument("--version", type=int, default=None, help="weights version (default: the newest)")
    export.add_argument(
        "--format",
        choices=("numpy", "onnx"),
        default="numpy",
        help="numpy: for steady-actor --policy (no torch); onnx: for ONNX Runtime in any language",
    )
    export.add_argument(
        "-o", "--output", type=Path, help="file to write (default: RUN-vVERSION.steady/.onnx)"
    )

    metrics = leaf(commands, "metrics", cmd_metrics, "summarise (or print) a run's metric series")
    metrics.add_argument("run")
    metrics.add_argument("--names", help="comma-separated metric names (default: all)")
    metrics.add_argument("--since-step", type=int)
    metrics.add_argument("--max-points", type=int)
    metrics.add_argument("--points", action="store_true", help="print every point, not a summary")

    episodes = leaf(commands, "episodes", cmd_episodes, "the run's latest episode reports")
    episodes.add_argument("run")
    episodes.add_argument("--kind", choices=("all", "train", "eval"), default="all")
    episodes.add_argument("--actor", help="only this actor's episodes")
    episodes.add_argument("--last", type=int, default=20, help="how many (default 20, at most 1000)")

    events = leaf(commands, "events", cmd_events, "follow a run's server-sent events")
    events.add_argument("run")
    events.add_argument("--count", type=int, default=0, help="stop after this many events")

    users = commands.add_parser("users", help="create users and their tokens (admin)")
    user_cmds = users.add_subparsers(dest="users_command", required=True, metavar="ACTION")
    user = leaf(user_cmds, "create", cmd_users_create, "create a user; prints its token once")
    user.add_argument("name")
    user.add_argument("--role", required=True, choices=("admin", "operator", "robot"))
    user.add_argument("--run-id", help="the one run a robot token may use")
    user.add_argument(
        "--actor-id", help="the one actor id a robot token registers as (and whose Zenoh login it gets)"
    )
    user.add_argument(
        "--actor-pool",
        metavar="ID,ID,...",
        help="the actor ids a robot token shared by a fleet registers as, one at a time",
    )
    return parser


def _print_api_error(exc: ApiError) -> None:
    print(f"steady: error: {exc.title}", file=sys.stderr)
    for line in exc.lines:
        print(f"  {line}", file=sys.stderr)
    if exc.status == 401:
        print("  (give a valid token with --token or STEADY_TOKEN)", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    url = args.api_url or os.environ.get("STEADY_API_URL") or DEFAULT_API_URL
    token = args.token or os.environ.get("STEADY_TOKEN")
    handler: Handler = args.handler
    try:
        api = ApiClient(url, token, timeout_s=args.timeout)
    except ValueError as exc:
        print(f"steady: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    try:
        with api:
            return handler(api, args)
    except ApiError as exc:
        _print_api_error(exc)
        return EXIT_REFUSED
    except ApiUnreachable as exc:
        print(f"steady: error: cannot reach the api: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE


if __name__ == "__main__":
    sys.exit(main())
