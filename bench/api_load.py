"""API load: REST latency under a paced load while two actors train through the api, and the rate at
which the api records episode and status messages that arrive over Zenoh.

Part 1, REST latency. A real api (`python -m steady_api serve`, SQLite file, Zenoh bridge, local
executor) runs a real tiny run created and started over REST: the api starts the learner, and two
`steady-actor --api-url URL --token T --run-id R` processes register and train on Pendulum-v1 at
`--control-hz` each. Once the learner trains (n_updates > 0) and episodes are recorded, the training
rate is measured for `--quiet-s` without load; then for each of `--rates` (ascending) an open-loop
generator sends that many requests/s for `--duration-s`, alternating `GET /api/v1/runs/{id}` (status)
and `GET /api/v1/runs/{id}/metrics` with the dashboard's query (return and continuity cost, train and
eval, max_points=500). Request i is due at t0 + i/rate whatever happened to the earlier ones
(requests are never held back waiting for answers; up to `--connections` keep-alive connections), and
its latency is measured from that due time, so a stall of the server shows up in every request that
should have been sent meanwhile (no coordinated omission). Also reported: the generator's own lateness
(sent - due), the achieved rate, the run's env steps/s and updates/s at each level and without load,
and the api process's CPU time per request (its CPU over the level less its CPU rate without load,
divided by the requests answered), a figure that holds whatever else the machine is running.

Part 2, recording rate. A second api (external executor: no learner process) gets a started run with
two registered workers. This process publishes synthetic `EpisodeReport` messages (encoded with
`steady_shared.protocol.codec.encode`, keys from `steady_shared.protocol.keys.Keys`,
`CongestionControl.BLOCK`) at increasing paced rates, `--step-s` seconds per rate, then `LearnerStatus`
messages carrying the metric
and counter names the real learner of part 1 reported. After each step it waits until the database
stops growing and the api's recorder queue is empty, then counts what reached the database
(read-only SQLite queries on the api's file: `episodes` rows, distinct `metric_points` steps) next to
the api's Prometheus counter of samples dropped because the recorder queue was full. recorded/s =
messages recorded / (time of the last new row - time of the first publish); missing = published but
not in the database when the wait ended (`--settle-s`), dropped = refused by the full recorder queue.
The first rate of a kind with messages missing ends that kind's sweep.

    .venv/bin/python bench/api_load.py --rates 100,150,200 --duration-s 30
    .venv/bin/python bench/api_load.py --part ingest --episode-rates 500,2000,8000
    .venv/bin/python bench/api_load.py --smoke   # both parts, 20 req/s for 2 s, 1 s per rate: SMOKE

Results: bench/results/api-load-<time>/ (results.json, latency.csv, ingest.csv, processes' logs).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import secrets
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import _smoke as smoke
import httpx
import numpy as np
from _common import (
    RESULTS,
    Proc,
    append_csv,
    endpoint,
    free_port,
    machine_line,
    spawn,
    stamp,
    write_json,
)

METRIC_NAMES = "episode/return,episode/continuity_cost,eval/return,eval/continuity_cost"
"""What the dashboard asks for."""

TINY_RUN: dict[str, Any] = {
    "env": "Pendulum-v1",
    "algorithm": "sac",
    "workers": 2,
    "seed": 0,
    "train_mode": "ratio",
    "hyperparams": {
        "policy_kwargs": {"net_arch": [64, 64]},
        "buffer_size": 50_000,
        "batch_size": 64,
        "learning_starts": 500,
        "use_sde": True,
        "sde_sample_freq": 8,
    },
    "eval": {"every_steps": 2000, "episodes": 1},
}


# -- the api process ---------------------------------------------------------------------------
@dataclass
class Api:
    proc: Proc
    url: str
    token: str
    zenoh: str
    db_path: Path
    http: httpx.Client = field(init=False)

    def __post_init__(self) -> None:
        self.http = httpx.Client(
            base_url=self.url, headers={"Authorization": f"Bearer {self.token}"}, timeout=30.0
        )

    def call(self, method: str, path: str, body: Any = None, **params: Any) -> Any:
        response = self.http.request(method, f"/api/v1{path}", json=body, params=params or None)
        if response.status_code >= 400:
            raise RuntimeError(f"{method} {path}: {response.status_code} {response.text[:500]}")
        return response.json() if response.content else None

    def prometheus(self) -> dict[str, float]:
        """The api's bridge counters and recorder queue from /metrics (name{labels} -> value)."""
        text = httpx.get(f"{self.url}/metrics", headers=self.http.headers, timeout=10).text
        out = {}
        for line in text.splitlines():
            if line.startswith(("steady_api_bridge_", "steady_api_recorder_queue")):
                name, _, value = line.rpartition(" ")
                out[name] = float(value)
        return out

    def stop(self) -> None:
        self.http.close()
        self.proc.stop(timeout_s=30)


def start_api(out: Path, name: str, executor: str) -> Api:
    port, zenoh_port = free_port(), free_port()
    token = f"bench-{secrets.token_hex(12)}"
    db_path = out / f"{name}.db"
    env = {
        "STEADY_DATABASE_URL": f"sqlite:///{db_path}",
        "STEADY_ADMIN_TOKEN": token,
        "STEADY_HOST": "127.0.0.1",
        "STEADY_PORT": str(port),
        "STEADY_ZENOH_LISTEN": json.dumps([endpoint(zenoh_port)]),
        "STEADY_RUNS_DIR": str(out / f"{name}-runs"),
        "STEADY_EXECUTOR": executor,
        "STEADY_LEARNER_TORCH_THREADS": "1",
        "STEADY_LOG_LEVEL": "warning",
    }
    proc = spawn(name, ["-m", "steady_api", "serve"], out / "processes", env_extra=env)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        if proc.returncode is not None:
            raise RuntimeError(f"{name} exited with {proc.returncode}:\n{proc.tail()}")
        try:
            if httpx.get(f"{url}/readyz", timeout=1).status_code == 200:
                break
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError(f"{name} not ready after 60 s:\n{proc.tail()}")
        time.sleep(0.2)
    return Api(proc, url, token, endpoint(zenoh_port), db_path)


def cpu_s(pid: int) -> float:
    """User + system CPU seconds a process has used (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def wait_for(what: str, timeout_s: float, check: Any, every_s: float = 0.5) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(every_s)
    raise RuntimeError(f"timed out after {timeout_s:.0f} s waiting for {what}")


# -- an open-loop HTTP/1.1 load generator (asyncio streams, keep-alive) ------------------------
@dataclass
class Sample:
    kind: str
    due: float
    sent: float
    done: float
    status: int
    size: int


class Pool:
    """Keep-alive connections to one host; a request takes an idle one or opens a new one."""

    def __init__(self, host: str, port: int, token: str, limit: int) -> None:
        self.host, self.port, self.limit = host, port, limit
        self.head = f"Host: {host}:{port}\r\nAuthorization: Bearer {token}\r\nAccept: application/json\r\n"
        self.idle: list[tuple[asyncio.StreamReader, asyncio.StreamWriter]] = []
        self.opened = 0
        self.slots = asyncio.Semaphore(limit)

    async def get(self, path: str) -> tuple[int, int]:
        async with self.slots:
            if self.idle:
                reader, writer = self.idle.pop()
            else:
                reader, writer = await asyncio.open_connection(self.host, self.port)
                self.opened += 1
            try:
                writer.write(f"GET {path} HTTP/1.1\r\n{self.head}\r\n".encode())
                head = await reader.readuntil(b"\r\n\r\n")
                status = int(head[9:12])
                match = re.search(rb"(?i)\r\ncontent-length:\s*(\d+)", head)
                if match is None:
                    raise RuntimeError(f"{path}: response without Content-Length")
                body = await reader.readexactly(int(match.group(1)))
            except BaseException:
                writer.close()
                raise
            if re.search(rb"(?i)\r\nconnection:\s*close", head):
                writer.close()
            else:
                self.idle.append((reader, writer))
            return status, len(body)

    def close(self) -> None:
        for _, writer in self.idle:
            writer.close()


async def paced_load(
    url: str, token: str, paths: list[tuple[str, str]], rate: float, duration_s: float, connections: int
) -> tuple[list[Sample], int]:
    host, port = url.removeprefix("http://").split(":")
    pool = Pool(host, int(port), token, connections)
    loop = asyncio.get_running_loop()
    samples: list[Sample] = []

    async def one(kind: str, path: str, due: float) -> None:
        sent = loop.time()
        try:
            status, size = await pool.get(path)
        except Exception:
            status, size = 0, 0
        samples.append(Sample(kind, due, sent, loop.time(), status, size))

    for kind, path in paths:  # open a connection and warm each route
        await one(kind, path, loop.time())
    samples.clear()
    total = int(rate * duration_s)
    start = loop.time() + 0.1
    tasks = []
    for i in range(total):
        due = start + i / rate
        delay = due - loop.time()
        if delay > 0:
            await asyncio.sleep(delay)
        kind, path = paths[i % len(paths)]
        tasks.append(asyncio.create_task(one(kind, path, due)))
    await asyncio.gather(*tasks)
    pool.close()
    return samples, pool.opened


def percentiles_ms(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    a = np.asarray(values) * 1000.0
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p90_ms": float(np.percentile(a, 90)),
        "p99_ms": float(np.percentile(a, 99)),
        "p99.9_ms": float(np.percentile(a, 99.9)),
        "max_ms": float(a.max()),
    }


# -- part 1 ------------------------------------------------------------------------------------
def training_rate(api: Api, run_id: str, seconds: float) -> dict[str, float]:
    """Env steps/s, gradient steps/s and episodes recorded/s of the run over `seconds`."""

    def read() -> tuple[float, int, int, int]:
        run = api.call("GET", f"/runs/{run_id}")
        episodes = api.call("GET", f"/runs/{run_id}/episodes", limit=1)["total"]
        return time.monotonic(), run["num_timesteps"], run["n_updates"], episodes

    c0 = cpu_s(api.proc.popen.pid)
    t0, s0, u0, e0 = read()
    time.sleep(seconds)
    t1, s1, u1, e1 = read()
    c1 = cpu_s(api.proc.popen.pid)
    dt = t1 - t0
    return {
        "env_steps_per_s": (s1 - s0) / dt,
        "updates_per_s": (u1 - u0) / dt,
        "episodes_per_s": (e1 - e0) / dt,
        "api_cpu_fraction": (c1 - c0) / dt,
    }


def load_level(
    api: Api,
    run_id: str,
    paths: list[tuple[str, str]],
    rate: float,
    args: argparse.Namespace,
    out: Path,
    quiet_cpu: float,
) -> dict[str, Any]:
    """One rate for `--duration-s`: latency per endpoint and the run's training rate meanwhile."""
    before = api.call("GET", f"/runs/{run_id}")
    episodes_before = api.call("GET", f"/runs/{run_id}/episodes", limit=1)["total"]
    c0 = cpu_s(api.proc.popen.pid)
    t0 = time.monotonic()
    samples, opened = asyncio.run(
        paced_load(api.url, api.token, paths, rate, args.duration_s, args.connections)
    )
    wall = time.monotonic() - t0
    api_cpu = cpu_s(api.proc.popen.pid) - c0
    after = api.call("GET", f"/runs/{run_id}")
    episodes_after = api.call("GET", f"/runs/{run_id}/episodes", limit=1)["total"]
    rows = []
    for kind in [*(k for k, _ in paths), "all"]:
        chosen = [s for s in samples if kind in ("all", s.kind)]
        ok = [s for s in chosen if s.status == 200]
        row = {
            "rate": rate,
            "endpoint": kind,
            "requests": len(chosen),
            "errors": len(chosen) - len(ok),
            **percentiles_ms([s.done - s.due for s in ok]),
            "mean_bytes": float(np.mean([s.size for s in ok])) if ok else 0.0,
        }
        rows.append(row)
        append_csv(out / "latency.csv", row)
    level = {
        "rate_offered": rate,
        "rate_achieved": len(samples) / (max(s.done for s in samples) - min(s.due for s in samples)),
        "connections_opened": opened,
        "latency": rows,
        "generator_lateness": percentiles_ms([s.sent - s.due for s in samples]),
        "api_cpu_fraction": api_cpu / wall,
        "api_cpu_ms_per_request": 1000 * (api_cpu - quiet_cpu * wall) / max(len(samples), 1),
        "training": {
            "env_steps_per_s": (after["num_timesteps"] - before["num_timesteps"]) / wall,
            "updates_per_s": (after["n_updates"] - before["n_updates"]) / wall,
            "episodes_per_s": (episodes_after - episodes_before) / wall,
        },
    }
    everything = rows[-1]
    print(
        f"{rate:g} req/s: achieved {level['rate_achieved']:.1f}/s, p50 {everything.get('p50_ms', 0):.1f} ms, "
        f"p99 {everything.get('p99_ms', 0):.1f} ms, errors {everything['errors']}, "
        f"api CPU {level['api_cpu_ms_per_request']:.2f} ms/request",
        flush=True,
    )
    return level


def part_load(args: argparse.Namespace, out: Path) -> dict[str, Any]:
    api = start_api(out, "api-load", "local")
    actors: list[Proc] = []
    run_id = ""
    try:
        # enough steps for start-up, the quiet window and the load, with minutes to spare
        budget = int(
            TINY_RUN["hyperparams"]["learning_starts"]
            + 2 * args.control_hz * (args.quiet_s + args.duration_s + 300)
        )
        spec = {**TINY_RUN, "name": "api-load", "total_timesteps": budget, "control_hz": args.control_hz}
        run = api.call("POST", "/runs", spec)
        run_id = run["id"]
        api.call("POST", f"/runs/{run_id}/start")
        for i in range(2):
            robot = api.call("POST", "/users", {"name": f"robot-{i}", "role": "robot", "run_id": run_id})
            argv = [
                "-m",
                "steady_actor.main",
                "--api-url",
                api.url,
                "--token",
                robot["token"],
                "--run-id",
                run_id,
            ]
            argv += ["--summary-file", str(out / f"actor-{i}.json")]
            actors.append(spawn(f"actor-{i}", argv, out / "processes"))
        print(f"run {run_id}: learner started by the api, 2 actors at {args.control_hz:g} Hz", flush=True)

        def training() -> bool:
            for actor in actors:
                if actor.returncode is not None:
                    raise RuntimeError(f"{actor.name} exited with {actor.returncode}:\n{actor.tail()}")
            current = api.call("GET", f"/runs/{run_id}")
            if current["state"] not in ("running",):
                raise RuntimeError(f"run is {current['state']}: {current.get('error')}")
            episodes = api.call("GET", f"/runs/{run_id}/episodes", limit=1)["total"]
            return bool(current["n_updates"] > 0 and episodes >= 2 and current["workers_online"] == 2)

        wait_for("the learner to train and episodes to be recorded", 240, training, every_s=1.0)
        status = api.call("GET", f"/runs/{run_id}")
        print(f"training: {status['num_timesteps']} steps, {status['n_updates']} updates", flush=True)
        quiet = training_rate(api, run_id, args.quiet_s)
        print(
            f"without load: {quiet['env_steps_per_s']:.0f} env steps/s, "
            f"{quiet['updates_per_s']:.0f} updates/s",
            flush=True,
        )

        paths = [
            ("GET /runs/{id}", f"/api/v1/runs/{run_id}"),
            ("GET /runs/{id}/metrics", f"/api/v1/runs/{run_id}/metrics?names={METRIC_NAMES}&max_points=500"),
        ]
        levels = [
            load_level(api, run_id, paths, rate, args, out, quiet["api_cpu_fraction"]) for rate in args.rates
        ]
        after = api.call("GET", f"/runs/{run_id}")
        series = api.call("GET", f"/runs/{run_id}/metrics", names=METRIC_NAMES)["series"]
        result = {
            "run_id": run_id,
            "control_hz": args.control_hz,
            "duration_s": args.duration_s,
            "training_quiet": quiet,
            "levels": levels,
            "metrics_points_at_end": {name: len(points) for name, points in series.items()},
            "learner_status_names": {
                "metrics": sorted(after["metrics"]),
                "counters": sorted(after["counters"]),
            },
        }
        print_load(result)
        return result
    finally:
        if run_id:
            try:
                if api.call("GET", f"/runs/{run_id}")["state"] in ("running", "paused"):
                    api.call("POST", f"/runs/{run_id}/stop", {"reason": "benchmark done"})
                for actor in actors:
                    actor.wait(60)
                wait_for(
                    "the run to finish",
                    90,
                    lambda: api.call("GET", f"/runs/{run_id}")["state"] in ("finished", "failed"),
                )
            except Exception as error:  # keep going: the api stop below ends what it started
                print(f"cleanup: {error}")
        for actor in actors:
            actor.stop(10)
        api.stop()


def print_load(result: dict[str, Any]) -> None:
    print(
        f"\nREST latency, open loop (measured from each request's due time), {result['duration_s']:g} s per "
        f"rate, while 2 actors at {result['control_hz']:g} Hz train through the api"
    )
    print(
        f"{'offered/s':>9}{'achieved/s':>11}  {'endpoint':<24}{'requests':>9}{'errors':>7}{'p50 ms':>9}"
        f"{'p90 ms':>9}{'p99 ms':>9}{'p99.9 ms':>10}{'max ms':>9}{'bytes':>7}"
    )
    for level in result["levels"]:
        for row in level["latency"]:
            print(
                f"{level['rate_offered']:>9g}{level['rate_achieved']:>11.1f}  {row['endpoint']:<24}"
                f"{row['requests']:>9}{row['errors']:>7}{row.get('p50_ms', 0):>9.2f}"
                f"{row.get('p90_ms', 0):>9.2f}"
                f"{row.get('p99_ms', 0):>9.2f}{row.get('p99.9_ms', 0):>10.2f}{row.get('max_ms', 0):>9.1f}"
                f"{row['mean_bytes']:>7.0f}"
            )
    print("\ngenerator lateness (sent - due) and training during each level:")
    quiet = result["training_quiet"]
    print(
        f"  no load: {quiet['env_steps_per_s']:.0f} env steps/s, {quiet['updates_per_s']:.0f} updates/s, "
        f"{quiet['episodes_per_s']:.2f} episodes/s recorded, "
        f"api CPU {100 * quiet['api_cpu_fraction']:.0f}% of a core"
    )
    for level in result["levels"]:
        late, train = level["generator_lateness"], level["training"]
        print(
            f"  {level['rate_offered']:g} req/s: lateness p50 {late['p50_ms']:.2f} ms, "
            f"p99 {late['p99_ms']:.2f} ms, "
            f"max {late['max_ms']:.1f} ms, {level['connections_opened']} connection(s); "
            f"{train['env_steps_per_s']:.0f} env steps/s, {train['updates_per_s']:.0f} updates/s, "
            f"{train['episodes_per_s']:.2f} episodes/s; "
            f"api CPU {100 * level['api_cpu_fraction']:.0f}% of a core, "
            f"{level['api_cpu_ms_per_request']:.2f} ms per request"
        )


# -- part 2 ------------------------------------------------------------------------------------
def count_rows(db_path: Path, run_id: str) -> tuple[int, int]:
    """(episodes rows, distinct metric_points steps) of the run, read-only."""
    with sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=10) as db:
        episodes = db.execute("SELECT COUNT(*) FROM episodes WHERE run_id = ?", (run_id,)).fetchone()[0]
        statuses = db.execute(
            "SELECT COUNT(DISTINCT step) FROM metric_points WHERE run_id = ?", (run_id,)
        ).fetchone()[0]
    return int(episodes), int(statuses)


def paced_publish(publishers: list[Any], payloads: list[bytes], rate: float) -> tuple[float, float]:
    """Put payloads[i] on publishers[i % n] at t0 + i/rate (sleeping between ticks, bursting when
    late); returns (time of the first put, time of the last put) in time.time()."""
    start = time.perf_counter()
    first = time.time()
    for i, payload in enumerate(payloads):
        due = start + i / rate
        wait = due - time.perf_counter()
        if wait > 0.0005:
            time.sleep(wait)
        publishers[i % len(publishers)].put(payload)
    return first, time.time()


def settle(api: Api, run_id: str, column: int, target: int, timeout_s: float) -> tuple[int, float]:
    """Poll until the count reaches `target`, or the api's recorder queue is empty and the count has
    not grown for 3 s; returns (count, time.time() it last grew)."""
    last, grew = count_rows(api.db_path, run_id)[column], time.time()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and last < target:
        time.sleep(0.05)
        now = count_rows(api.db_path, run_id)[column]
        if now != last:
            last, grew = now, time.time()
        elif time.time() - grew > 3.0 and api.prometheus().get("steady_api_recorder_queue", 0) == 0:
            break
    return last, grew


def part_ingest(
    args: argparse.Namespace, out: Path, status_names: dict[str, list[str]] | None
) -> dict[str, Any]:
    import zenoh
    from steady_shared.protocol.codec import encode
    from steady_shared.protocol.keys import Keys
    from steady_shared.protocol.messages import EpisodeReport, LearnerStatus
    from steady_shared.zenoh.session import ZenohSettings, open_session

    api = start_api(out, "api-ingest", "external")
    session = None
    try:
        run = api.call("POST", "/runs", {**TINY_RUN, "name": "api-ingest", "total_timesteps": 10**9})
        run_id = run["id"]
        api.call("POST", f"/runs/{run_id}/start")
        actor_ids = [
            api.call("POST", f"/runs/{run_id}/workers/register", {"actor_id": f"worker-{i}"})["actor_id"]
            for i in range(2)
        ]
        keys = Keys(run_id)
        session = open_session(ZenohSettings(connect=(api.zenoh,), listen=("tcp/127.0.0.1:0",)))
        time.sleep(1.0)
        block = zenoh.CongestionControl.BLOCK
        episode_pubs = [
            session.declare_publisher(keys.episodes(a), congestion_control=block) for a in actor_ids
        ]
        status_pub = [session.declare_publisher(keys.learner_status(), congestion_control=block)]
        names = status_names or {
            "metrics": [
                "train/actor_loss", "train/critic_loss", "train/ent_coef", "train/ent_coef_loss",
                "train/learning_rate", "rollout/ep_rew_mean", "rollout/ep_len_mean", "time/fps",
            ],
            "counters": [
                "transport/transitions", "transport/batches", "transport/lost", "transport/late",
                "transport/duplicates", "transport/rejected", "transport/after_budget",
            ],
        }  # fmt: skip
        seq = {"episode": 0, "status": 0}
        steps = {a: 0 for a in actor_ids}
        rows = []

        def episodes(n: int) -> list[bytes]:
            out = []
            for i in range(n):
                actor = actor_ids[i % len(actor_ids)]
                steps[actor] += 200
                k = seq["episode"] // len(actor_ids)
                out.append(
                    encode(
                        EpisodeReport(
                            run_id=run_id, actor_id=actor, seq=k, policy_version=k, episode=k,
                            steps_total=steps[actor], length=200, episode_return=-1000.0 + (k % 500),
                            continuity_cost=0.5, deterministic=(k % 10 == 9), achieved_hz=50.0,
                            jitter_p99_ms=0.3, dropped_batches=0,
                        )
                    )
                )  # fmt: skip
                seq["episode"] += 1
            return out

        def statuses(n: int) -> list[bytes]:
            out = []
            for _ in range(n):
                s = seq["status"]
                out.append(
                    encode(
                        LearnerStatus(
                            run_id=run_id, seq=s, num_timesteps=1000 * (s + 1), total_timesteps=10**9,
                            n_updates=900 * (s + 1), weights_version=s, episodes=s,
                            counters={name: s for name in names["counters"]},
                            metrics={name: float(s % 97) / 7.0 for name in names["metrics"]},
                        )
                    )
                )  # fmt: skip
                seq["status"] += 1
            return out

        plans = [("episode", r, episodes, episode_pubs, 0) for r in args.episode_rates]
        plans += [("status", r, statuses, status_pub, 1) for r in args.status_rates]
        print(
            f"\nrecording rate: synthetic messages over Zenoh into run {run_id} "
            f"(status: {len(names['metrics'])} metrics + {len(names['counters'])} counters each)"
        )
        print(
            f"{'kind':<8}{'offered/s':>10}{'sent/s':>9}{'published':>10}{'recorded':>9}{'missing':>8}"
            f"{'recorded/s':>11}{'drain s':>8}{'dropped':>8}{'api CPU ms/msg':>15}"
        )
        saturated: set[str] = set()
        for kind, rate, make, pubs, column in plans:
            if kind in saturated:
                continue
            payloads = make(int(rate * args.step_s))
            before = count_rows(api.db_path, run_id)[column]
            prom0 = api.prometheus()
            c0 = cpu_s(api.proc.popen.pid)
            first, last_put = paced_publish(pubs, payloads, rate)
            recorded, grew = settle(api, run_id, column, before + len(payloads), args.settle_s)
            prom1 = api.prometheus()
            api_cpu = cpu_s(api.proc.popen.pid) - c0
            got = recorded - before
            dropped = prom1.get("steady_api_bridge_dropped_total", 0) - prom0.get(
                "steady_api_bridge_dropped_total", 0
            )
            row = {
                "kind": kind,
                "offered_per_s": rate,
                "sent_per_s": len(payloads) / max(last_put - first, 1e-9),
                "published": len(payloads),
                "recorded": got,
                "missing": len(payloads) - got,
                "recorded_per_s": got / max(grew - first, 1e-9),
                "drain_s": max(0.0, grew - last_put),
                "dropped_queue_full": dropped,
                "api_cpu_ms_per_message": 1000 * api_cpu / max(len(payloads), 1),
            }
            rows.append(row)
            append_csv(out / "ingest.csv", row)
            print(
                f"{kind:<8}{rate:>10g}{row['sent_per_s']:>9.0f}{row['published']:>10}{got:>9}{row['missing']:>8}"
                f"{row['recorded_per_s']:>11.0f}{row['drain_s']:>8.2f}{dropped:>8.0f}"
                f"{row['api_cpu_ms_per_message']:>15.3f}",
                flush=True,
            )
            if row["missing"] > 0 or dropped > 0:
                saturated.add(kind)  # higher rates of this kind would only fall further behind
        rest_total = api.call("GET", f"/runs/{run_id}/episodes", limit=1)["total"]
        db_total = count_rows(api.db_path, run_id)[0]
        return {
            "run_id": run_id,
            "steps": rows,
            "episodes_rest_total": rest_total,
            "episodes_db_total": db_total,
        }
    finally:
        if session is not None:
            session.close()
        api.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("both", "load", "ingest"), default="both")
    parser.add_argument(
        "--rates",
        type=lambda v: [float(x) for x in v.split(",")],
        default=[100, 150, 200],
        help="REST request rates (requests/s, open loop), one after the other.",
    )
    parser.add_argument("--duration-s", type=float, default=30.0, help="Length of each rate's load.")
    parser.add_argument("--quiet-s", type=float, default=20.0, help="Training measured without load first.")
    parser.add_argument("--connections", type=int, default=64, help="Most keep-alive connections.")
    parser.add_argument("--control-hz", type=float, default=50.0, help="Each actor's control rate.")
    parser.add_argument(
        "--episode-rates",
        type=lambda s: [float(x) for x in s.split(",")],
        default=[100, 500, 1000, 2000, 4000, 8000],
    )
    parser.add_argument(
        "--status-rates", type=lambda s: [float(x) for x in s.split(",")], default=[10, 100, 500, 1000]
    )
    parser.add_argument("--step-s", type=float, default=5.0, help="Seconds of publishing per rate.")
    parser.add_argument("--settle-s", type=float, default=60.0, help="Most seconds to wait for the database.")
    smoke.add_flag(parser)
    args = parser.parse_args()
    if args.smoke:
        smoke.banner("api_load")
        args.part, args.rates, args.duration_s, args.quiet_s, args.control_hz = (
            "both",
            [20.0],
            2.0,
            2.0,
            100.0,
        )
        args.episode_rates, args.status_rates, args.step_s, args.settle_s = [50.0], [20.0], 1.0, 30.0

    out = smoke.out("api-load") if args.smoke else RESULTS / f"api-load-{stamp()}"
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {"machine": machine_line(), "args": vars(args)}
    print(results["machine"], flush=True)
    status_names = None
    if args.part in ("both", "load"):
        results["load"] = part_load(args, out)
        status_names = results["load"]["learner_status_names"]
        write_json(out / "results.json", results)
    if args.part in ("both", "ingest"):
        results["ingest"] = part_ingest(args, out, status_names)
    results["machine_after"] = machine_line()
    write_json(out / "results.json", results)
    print(f"\nresults: {out}")
    if args.smoke:
        level = results["load"]["levels"][0]
        smoke.require(level["latency"][-1]["requests"] > 0, "no REST request was answered")
        smoke.figures(
            "api_load",
            {
                "rest": {k: level[k] for k in ("rate_offered", "rate_achieved", "api_cpu_ms_per_request")},
                "rest_latency": level["latency"],
                "ingest": [
                    {k: row[k] for k in ("kind", "offered_per_s", "published", "recorded", "missing")}
                    for row in results["ingest"]["steps"]
                ],
            },
        )


if __name__ == "__main__":
    main()
