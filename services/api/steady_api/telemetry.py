"""Prometheus metrics of the api process (`GET /metrics`), on a registry owned by one app.

Request counts and latencies per route template, what the Zenoh bridge received, recorded and
dropped, and, collected at scrape time from the database, runs per state and workers online, and
each active run's training figures (`steady_run_*`, labelled by run: steps, gradient steps, weights
version, episodes, the workers' latest mean return and continuity cost, transitions lost and refused,
health counters). Finished runs drop out, so the series stay as many as the runs in progress.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram
from prometheus_client.core import GaugeMetricFamily
from prometheus_client.registry import Collector
from starlette.types import ASGIApp, Message, Receive, Scope, Send


class Telemetry:
    def __init__(self) -> None:
        self.registry = CollectorRegistry(auto_describe=True)
        self.requests = Counter(
            "steady_api_requests",
            "HTTP requests answered, by method, route template and status code.",
            ["method", "route", "status"],
            registry=self.registry,
        )
        self.latency = Histogram(
            "steady_api_request_duration_seconds",
            "Time to answer an HTTP request (until the response starts), by method and route template.",
            ["method", "route"],
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0),
            registry=self.registry,
        )
        self.bridge_received = Counter(
            "steady_api_bridge_received", "Zenoh samples received, by kind.", ["kind"], registry=self.registry
        )
        self.bridge_recorded = Counter(
            "steady_api_bridge_recorded",
            "Messages written to the database, by kind.",
            ["kind"],
            registry=self.registry,
        )
        self.bridge_dropped = Counter(
            "steady_api_bridge_dropped",
            "Zenoh samples dropped because the recorder queue was full.",
            registry=self.registry,
        )
        self.bridge_rejected = Counter(
            "steady_api_bridge_rejected",
            "Zenoh payloads that failed to decode or named the wrong run/actor, by kind.",
            ["kind"],
            registry=self.registry,
        )
        self.commands = Counter(
            "steady_api_commands_published",
            "Command messages published to runs, by command.",
            ["command"],
            registry=self.registry,
        )
        self.recorder_queue = Gauge(
            "steady_api_recorder_queue", "Messages waiting to be recorded.", registry=self.registry
        )
        self.sse_clients = Gauge(
            "steady_api_sse_clients", "Open server-sent-event streams.", registry=self.registry
        )

    def add_state_collector(self, read: Callable[[], tuple[dict[str, int], int]]) -> None:
        """Expose `read()` -> ({state: runs}, workers online) as gauges at each scrape."""
        self.registry.register(_StateCollector(read))

    def add_training_collector(self, read: Callable[[], list[RunFigures]]) -> None:
        """Expose `read()` -> each active run's figures as `steady_run_*` gauges at each scrape."""
        self.registry.register(_TrainingCollector(read))


RunFigures = dict[str, Any]
"""One run's figures at a scrape: "run_id" and each `TRAINING_FIGURES` name (None: not known yet)."""
TRAINING_FIGURES = {
    "timesteps": "Environment steps the learner has counted (num_timesteps).",
    "gradient_steps": "Gradient steps the learner has taken (n_updates).",
    "weights_version": "Newest weights version published.",
    "episodes": "Episodes the learner has counted.",
    "workers_online": "Workers of the run whose liveliness token is up.",
    "last_return": "Mean over the run's training workers of their latest episode return.",
    "continuity_cost": "Mean over the run's training workers of their latest episode's continuity cost.",
    "transitions": "Transitions the learner stored (transport/transitions).",
    "lost_batches": "Batches the learner counts as lost (transport/lost).",
    "rejected": "Messages the learner refused (transport/rejected).",
    "rejected_transitions": "Transitions in refused batches (transport/rejected_transitions).",
    "critic_loss_explosions": "Training chunks whose critic loss exploded (health/critic_loss_explosions).",
    "intervened_steps": "Stored transitions an intervention source commanded (interventions/steps).",
    "intervention_rate": "Share of the recent training episodes' steps an intervention source commanded "
    "(rollout/intervention_rate).",
}


class _StateCollector(Collector):
    def __init__(self, read: Callable[[], tuple[dict[str, int], int]]) -> None:
        self._read = read

    def collect(self) -> Iterable[GaugeMetricFamily]:
        try:
            runs, online = self._read()
        except Exception:  # a scrape must not fail because the database is busy
            return
        family = GaugeMetricFamily("steady_api_runs", "Runs by state.", labels=["state"])
        for state, count in sorted(runs.items()):
            family.add_metric([state], count)
        yield family
        yield GaugeMetricFamily(
            "steady_api_workers_online", "Workers whose liveliness token is up.", value=online
        )


RUN_COUNTER_FIGURES = {
    "transitions": "transport/transitions",
    "lost_batches": "transport/lost",
    "rejected": "transport/rejected",
    "rejected_transitions": "transport/rejected_transitions",
    "critic_loss_explosions": "health/critic_loss_explosions",
    "intervened_steps": "interventions/steps",
}
"""steady_run_* figures read from the learner's counters (the run's latest status)."""


class _TrainingCollector(Collector):
    def __init__(self, read: Callable[[], list[RunFigures]]) -> None:
        self._read = read

    def collect(self) -> Iterable[GaugeMetricFamily]:
        try:
            runs = self._read()
        except Exception:  # a scrape must not fail because the database is busy
            return
        for name, help_text in TRAINING_FIGURES.items():
            family = GaugeMetricFamily(f"steady_run_{name}", help_text, labels=["run"])
            for run in runs:
                value = run.get(name)
                if value is not None:
                    family.add_metric([run["run_id"]], float(value))
            yield family


class RequestMetrics:
    """ASGI middleware counting requests by route template (not raw path: ids stay out of labels)."""

    def __init__(self, app: ASGIApp, telemetry: Telemetry) -> None:
        self.app = app
        self.telemetry = telemetry

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        status: dict[str, Any] = {"code": 500, "observed": False}

        def observe() -> None:
            if status["observed"]:
                return
            status["observed"] = True
            route = scope.get("route")
            template = getattr(route, "path", None) or "unmatched"
            method = scope.get("method", "GET")
            self.telemetry.latency.labels(method, template).observe(time.perf_counter() - started)
            self.telemetry.requests.labels(method, template, str(status["code"])).inc()

        async def wrapped_send(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
                observe()
            await send(message)

        try:
            await self.app(scope, receive, wrapped_send)
        finally:
            observe()
