"""Workers: registration (slot, noise seed, spec, Zenoh endpoints, actor argv), list, reseed, noise.

A worker is a training slot (role train, slots 0..workers-1, one noise stream each) or an evaluation
actor (role eval, only in a run whose spec sets eval.every_steps, at most EVALUATORS_PER_RUN): it is
numbered after the training slots, so it never takes one, has no noise stream (seed 0; reseed and
noise answer 409) and is started with `--role eval`.
"""

from __future__ import annotations

import json
import logging
import secrets
from collections.abc import Callable, Sequence
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Body, HTTPException, Path
from sqlalchemy import func, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from steady_shared.protocol.codec import ProtocolError, decode
from steady_shared.protocol.messages import PolicyWeights

from steady_api import lifecycle, models
from steady_api.auth import Principal
from steady_api.deps import DbDep, PrincipalDep, RunId, Services, ServicesDep, readable_run
from steady_api.models import utcnow
from steady_api.noise import NoiseReplay, NoiseUnavailable, noise_shape
from steady_api.schemas import (
    Assignment,
    NoiseOut,
    RefusalReport,
    RegisterRequest,
    ReseedRequest,
    WorkerOut,
    ZenohEndpoints,
    responses,
)
from steady_api.spec import RunSpec
from steady_api.zenoh_login import zenoh_login

log = logging.getLogger(__name__)
router = APIRouter(prefix="/api/v1/runs/{run_id}/workers", tags=["workers"])

ERRORS = responses(401, 403, 404)
CONFLICT = responses(409)
REGISTER_STATES = ("created", "running", "paused")
EVALUATORS_PER_RUN = 4
"""Evaluation actors a run takes at most (each evaluates every point; more would repeat the work)."""
SDE_STRATEGIES = ("gsde", "sde_obs")

Slot = Annotated[int, Path(ge=0, le=10_000)]


def slot_seed(run_seed: int, slot: int) -> int:
    """A slot's noise seed: `SeedSequence([run seed, slot])`, first 32-bit word. Distinct streams per
    slot, and the same run seed always hands out the same seeds (a run can be reproduced)."""
    return int(np.random.SeedSequence([run_seed, slot]).generate_state(1, np.uint32)[0])


def run_slot_seed(spec: RunSpec, slot: int) -> int:
    """The noise seed a run hands to a slot: slot 0's seed for every slot with `shared_noise` (one
    stream for all workers, the paper's ablation), else `slot_seed(seed, slot)`."""
    return slot_seed(spec.seed, 0 if spec.shared_noise else slot)


def env_seed(run_seed: int, slot: int) -> int:
    """A slot's env seed (resets, warm-up actions): `SeedSequence([run seed, slot, 1])`, first word."""
    return int(np.random.SeedSequence([run_seed, slot, 1]).generate_state(1, np.uint32)[0])


def worker_counter(counters: dict[str, object], actor_id: str, name: str) -> int | None:
    """The learner's per-worker counter `worker/{actor_id}/{name}` (PPO/A2C runs), None if absent."""
    value = counters.get(f"worker/{actor_id}/{name}")
    return int(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def worker_out(
    worker: models.Worker, counters: dict[str, object] | None = None, weights_version: int | None = None
) -> WorkerOut:
    """A worker row for the api; `counters` are the run's latest learner counters and
    `weights_version` the policy version of the worker's latest training episode report."""
    counters = counters if isinstance(counters, dict) else {}
    return WorkerOut(
        slot=worker.slot,
        actor_id=worker.actor_id,
        role="eval" if worker.role == "eval" else "train",
        online=worker.online,
        last_seen=worker.last_seen,
        steps=worker.steps,
        episodes=worker.episodes,
        continuity_cost=worker.continuity_cost,
        last_return=worker.last_return,
        noise_seed=worker.noise_seed,
        noise_resamples=worker.noise_resamples,
        reseeds=worker.reseeds,
        registered=worker.registered,
        registered_at=worker.registered_at,
        refusal=worker.refusal,
        refused_at=worker.refused_at,
        weights_version=weights_version,
        rollouts=worker_counter(counters, worker.actor_id, "fragments"),
        stragglers=worker_counter(counters, worker.actor_id, "stragglers"),
        stale=worker_counter(counters, worker.actor_id, "stale"),
    )


def latest_versions(db: Session, run_id: str) -> dict[str, int]:
    """actor id -> the highest policy version among its training episode reports."""
    rows = db.execute(
        select(models.Episode.actor_id, func.max(models.Episode.policy_version))
        .where(models.Episode.run_id == run_id, models.Episode.deterministic.is_(False))
        .group_by(models.Episode.actor_id)
    )
    return {str(actor): int(version) for actor, version in rows if version is not None}


def actor_argv(run: models.Run, spec: RunSpec, worker: models.Worker, zenoh: ZenohEndpoints) -> list[str]:
    """steady-actor's command line for this worker."""
    argv = [
        "--run-id",
        run.id,
        "--actor-id",
        worker.actor_id,
        "--env",
        spec.env,
        "--seed",
        str(env_seed(spec.seed, worker.slot)),
        "--control-hz",
        repr(float(spec.control_hz)),
    ]
    evaluator = worker.role == "eval"
    argv += ["--role", "eval"] if evaluator else ["--noise-seed", str(worker.noise_seed)]
    if spec.env_kwargs:
        argv += ["--env-kwargs", json.dumps(spec.env_kwargs, separators=(",", ":"))]
    for module in spec.env_imports:
        argv += ["--env-import", module]
    for wrapper in spec.wrappers:
        argv += ["--wrapper", wrapper]
    if spec.sync_at_reset and not evaluator:
        argv.append("--sync-at-reset")
    if spec.barrier is not None:
        argv += ["--barrier", spec.barrier]
    argv += ["--zenoh-mode", zenoh.mode]
    for endpoint in zenoh.connect:
        argv += ["--zenoh-connect", endpoint]
    for endpoint in zenoh.listen:
        argv += ["--zenoh-listen", endpoint]
    if zenoh.user is not None:
        argv += ["--zenoh-user", zenoh.user]
    return argv


def _worker_or_404(db: Session, run_id: str, slot: int) -> models.Worker:
    worker = db.scalar(
        select(models.Worker).where(models.Worker.run_id == run_id, models.Worker.slot == slot)
    )
    if worker is None:
        raise HTTPException(404, detail=f"run {run_id} has no worker in slot {slot}")
    return worker


def _training_worker_or_409(db: Session, run_id: str, slot: int) -> models.Worker:
    worker = _worker_or_404(db, run_id, slot)
    if worker.role == "eval":
        detail = f"slot {slot} of run {run_id} is the evaluation actor {worker.actor_id}: no noise stream"
        raise HTTPException(409, detail=detail)
    return worker


@router.get("", response_model=list[WorkerOut], responses=ERRORS)
def list_workers(run_id: RunId, db: DbDep, principal: PrincipalDep) -> list[WorkerOut]:
    """The run's workers by slot, with liveliness, progress and noise stream; for PPO/A2C runs also
    each worker's rollouts trained on, stragglers and stale transitions (the learner's counters)."""
    run = readable_run(principal, db, run_id, robot_allowed=True)
    rows = db.scalars(
        select(models.Worker).where(models.Worker.run_id == run_id).order_by(models.Worker.slot)
    )
    versions = latest_versions(db, run_id)
    return [worker_out(w, run.counters, versions.get(w.actor_id)) for w in rows]


def _conflict(run: models.Run, detail: str) -> HTTPException:
    return HTTPException(409, detail=detail, headers={"X-Steady-State": run.state})


def _claim(
    db: Session,
    run: models.Run,
    spec: RunSpec,
    actor_id: str | None,
    role: str,
    principal: Principal,
    login: Callable[[str], object],
) -> models.Worker:
    """The worker `principal` registers as: its own again, or a new one in a free slot. Nothing is
    written before every check passed: an actor id held by another robot token is a 409, and so is
    one without Zenoh credentials (`login` raises), so a refusal takes no slot. A pool token that
    names no actor id gets the first id of its pool that this run has not registered."""
    # Claims of one run take turns: the transaction's first write is to the run's row (PostgreSQL: a
    # row lock; SQLite: the write lock), held to commit, so the workers read next include every claim
    # committed before. Without it, robots registering at once raced for the same free slot.
    db.execute(update(models.Run).where(models.Run.id == run.id).values(state=models.Run.state))
    workers = db.scalars(select(models.Worker).where(models.Worker.run_id == run.id)).all()
    robot = principal.user_id if principal.role == "robot" else None
    if actor_id is None and principal.role == "robot" and principal.actor_pool is not None:
        registered = {w.actor_id for w in workers}
        actor_id = next((a for a in principal.actor_pool if a not in registered), None)
        if actor_id is None:
            raise _conflict(
                run, f"every actor id of this robot token's pool is registered in run {run.id}: name one"
            )
    if actor_id is not None:
        for worker in workers:
            if worker.actor_id == actor_id:
                if worker.role != role:
                    held = "an evaluation actor" if worker.role == "eval" else "a training slot"
                    raise _conflict(run, f"actor {actor_id} of run {run.id} is {held}, not role {role}")
                if robot is not None and worker.user_id not in (None, robot):
                    raise _conflict(run, f"actor {actor_id} of run {run.id} is held by another robot token")
                login(actor_id)
                worker.registered = True
                worker.refusal = worker.refused_at = None  # a robot that registers again is back
                if worker.user_id is None:
                    worker.user_id = robot
                db.commit()
                return worker
    if role == "eval":
        return _claim_evaluator(db, run, spec, actor_id, workers, robot, login)
    taken = {w.slot for w in workers}
    free = [slot for slot in range(spec.workers) if slot not in taken]
    if not free:
        raise HTTPException(
            409,
            detail=f"all {spec.workers} worker slot(s) of run {run.id} are taken",
            headers={"X-Steady-State": run.state},
        )
    slot = free[0]
    name = actor_id or f"worker-{slot}"
    if actor_id is None and any(w.actor_id == name for w in workers):
        name = f"worker-{slot}-{secrets.token_hex(2)}"
    login(name)
    seed = run_slot_seed(spec, slot)
    return _add_worker(db, run, slot=slot, actor_id=name, role="train", noise_seed=seed, user_id=robot)


def _claim_evaluator(
    db: Session,
    run: models.Run,
    spec: RunSpec,
    actor_id: str | None,
    workers: Sequence[models.Worker],
    robot: int | None,
    login: Callable[[str], object],
) -> models.Worker:
    """A new evaluation actor: the first slot after the training slots and every worker listed."""
    if not spec.eval.every_steps:
        raise _conflict(run, f"run {run.id} has no evaluation (its spec's eval.every_steps is 0)")
    evaluators = [w for w in workers if w.role == "eval"]
    if len(evaluators) >= EVALUATORS_PER_RUN:
        names = ", ".join(sorted(w.actor_id for w in evaluators))
        raise _conflict(
            run,
            f"run {run.id} has its {EVALUATORS_PER_RUN} evaluation actors ({names}); "
            "register with one of their actor ids to take its place",
        )
    ids = {w.actor_id for w in workers}
    name = actor_id or next(f"eval-{n}" for n in range(len(workers) + 1) if f"eval-{n}" not in ids)
    slot = max([spec.workers - 1, *(w.slot for w in workers)]) + 1
    login(name)
    return _add_worker(db, run, slot=slot, actor_id=name, role="eval", noise_seed=0, user_id=robot)


def _add_worker(
    db: Session, run: models.Run, *, slot: int, actor_id: str, role: str, noise_seed: int, user_id: int | None
) -> models.Worker:
    """Store a newly registered worker (no steps, episodes or resamples yet) and commit."""
    worker = models.Worker(
        run_id=run.id,
        slot=slot,
        actor_id=actor_id,
        user_id=user_id,
        role=role,
        noise_seed=noise_seed,
        noise_resamples=0,
        reseeds=0,
        registered=True,
        online=False,
        steps=0,
        episodes=0,
    )
    db.add(worker)
    db.commit()
    return worker


def robot_actor_id(principal: Principal, actor_id: str | None, *, secured: bool) -> str | None:
    """The actor id a robot token may ask for (None: the registration picks): a token bound to one id
    registers only as it, a pool token only as one of its pool (403 otherwise). With Zenoh security
    (`secured`), where an actor id is a login valid in every run, a token bound to neither is refused."""
    if principal.actor_id is not None:
        if actor_id not in (None, principal.actor_id):
            raise HTTPException(
                403, detail=f"this robot token belongs to actor {principal.actor_id}, not {actor_id}"
            )
        return principal.actor_id
    if principal.actor_pool is not None:
        if actor_id is not None and actor_id not in principal.actor_pool:
            raise HTTPException(403, detail=f"actor {actor_id} is not in this robot token's actor_pool")
        return actor_id
    if secured:
        raise HTTPException(
            403,
            detail="with Zenoh security every robot token names its actor ids (each is a Zenoh login valid "
            "in every run): create it with actor_id or actor_pool (steady users create --actor-id)",
        )
    return actor_id


def refuse_bound_elsewhere(db: Session, run: models.Run, actor_id: str, robot: int | None) -> None:
    """409 when another robot token is bound to this actor id (its actor_id): that robot's id, in
    every run, is its token's alone."""
    holder = db.scalars(
        select(models.User).where(models.User.actor_id == actor_id, models.User.id != (robot or 0))
    ).first()
    if holder is not None:
        raise _conflict(run, f"actor {actor_id} belongs to another robot token ({holder.name!r})")


@router.post("/register", response_model=Assignment, responses={**ERRORS, **CONFLICT})
def register_worker(
    run_id: RunId,
    services: ServicesDep,
    db: DbDep,
    principal: PrincipalDep,
    body: Annotated[RegisterRequest | None, Body()] = None,
) -> Assignment:
    """Claim a worker slot (a robot token of this run, or an operator), or with role eval join as an
    evaluation actor. Registering again with the same actor_id returns the same slot and seed."""
    run = readable_run(principal, db, run_id, robot_allowed=True)
    if run.state not in REGISTER_STATES:
        raise lifecycle.IllegalTransition(run_id, "register", run.state)
    spec = RunSpec.from_stored(run.spec)
    actor_id = body.actor_id if body else None
    role = body.role if body else "train"
    security = services.settings.zenoh_security
    if principal.role == "robot":
        actor_id = robot_actor_id(principal, actor_id, secured=security is not None)

    def login(name: str) -> None:  # with Zenoh security, no slot for an actor id without credentials
        zenoh_login(security, name)
        if principal.role == "robot":
            refuse_bound_elsewhere(db, run, name, principal.user_id)

    for attempt in range(3):  # two robots registering at once: the unique (run, slot) decides
        try:
            worker = _claim(db, run, spec, actor_id, role, principal, login)
            break
        except IntegrityError:
            db.rollback()
            if attempt == 2:
                raise HTTPException(409, detail="worker registration raced; try again") from None
    user, password = zenoh_login(services.settings.zenoh_security, worker.actor_id)
    zenoh = ZenohEndpoints(
        mode=services.settings.actor_zenoh_mode,
        connect=services.executor.actor_endpoints(run.learner_endpoint),
        listen=list(services.settings.actor_zenoh_listen),
        user=user,
        password=password,
    )
    return Assignment(
        run_id=run.id,
        actor_id=worker.actor_id,
        role="eval" if worker.role == "eval" else "train",
        slot=worker.slot,
        noise_seed=worker.noise_seed,
        spec=spec,
        zenoh=zenoh,
        argv=actor_argv(run, spec, worker, zenoh),
    )


@router.post("/refusal", response_model=WorkerOut, responses={**ERRORS, **responses(404)})
def report_refusal(
    run_id: RunId, services: ServicesDep, db: DbDep, principal: PrincipalDep, body: RefusalReport
) -> WorkerOut:
    """A registered robot refuses its assignment (its allow-list, or an env it cannot make) and says
    why: the worker shows it (`refusal`), a `worker` event carries it, and when as many training
    robots as the run has slots have refused and none is online, the running or paused run fails
    with the reason (its learner is told to stop), instead of waiting for robots that will not come."""
    run = readable_run(principal, db, run_id, robot_allowed=True)
    worker = db.scalar(
        select(models.Worker).where(models.Worker.run_id == run_id, models.Worker.actor_id == body.actor_id)
    )
    if worker is None:
        raise HTTPException(404, detail=f"run {run_id} has no registered actor {body.actor_id}")
    if principal.role == "robot" and worker.user_id not in (None, principal.user_id):
        raise HTTPException(403, detail=f"actor {body.actor_id} of run {run_id} is another robot token's")
    worker.refusal, worker.refused_at, worker.online = body.reason, utcnow(), False
    db.commit()
    log.warning("run %s: robot %s refused its assignment: %s", run_id, body.actor_id, body.reason)
    services.hub.publish(
        "worker", run_id, {"actor_id": worker.actor_id, "slot": worker.slot, "refusal": body.reason}
    )
    workers = db.scalars(select(models.Worker).where(models.Worker.run_id == run_id)).all()
    refusing = [w for w in workers if w.role == "train" and w.refusal]
    slots = RunSpec.from_stored(run.spec).workers
    if run.state in ("running", "paused") and len(refusing) >= slots and not any(w.online for w in workers):
        error = f"every robot refused the run; {worker.actor_id}: {body.reason}"
        if services.bridge is not None:
            services.bridge.command(run_id, "stop", error)
        previous = run.state
        if (state := lifecycle.finish(db, run_id, failed=True, error=error)) is not None:
            services.hub.publish("state", run_id, {"state": state, "previous": previous, "error": error})
    db.refresh(worker)
    return worker_out(worker)


@router.post("/{slot}/reseed", response_model=WorkerOut, responses={**ERRORS, **CONFLICT})
def reseed_worker(
    run_id: RunId,
    slot: Slot,
    services: ServicesDep,
    db: DbDep,
    principal: PrincipalDep,
    body: Annotated[ReseedRequest | None, Body()] = None,
) -> WorkerOut:
    """Restart a worker's noise stream from a new seed (given, or random); the actor is told over Zenoh."""
    run = readable_run(principal, db, run_id, robot_allowed=False)
    if run.state in lifecycle.TERMINAL:
        raise lifecycle.IllegalTransition(run_id, "reseed", run.state)
    worker = _training_worker_or_409(db, run_id, slot)
    seed = body.seed if body is not None and body.seed is not None else secrets.randbits(32)
    worker.noise_seed = seed
    worker.noise_resamples = 0
    worker.reseeds += 1
    db.commit()
    if services.bridge is not None:
        services.bridge.command(
            run_id, "reseed", f"slot {slot} reseeded", actor_id=worker.actor_id, seed=seed
        )
    services.hub.publish("worker", run_id, {"actor_id": worker.actor_id, "slot": slot, "noise_seed": seed})
    return worker_out(worker, run.counters, latest_versions(db, run_id).get(worker.actor_id))


def _noise(services: Services, run_id: str, worker: models.Worker, strategy: str, algorithm: str) -> NoiseOut:
    if strategy not in SDE_STRATEGIES:
        raise NoiseUnavailable(f"the run's exploration strategy {strategy} has no exploration matrix")
    payload = services.bridge.latest_weights(run_id) if services.bridge is not None else None
    if payload is None:
        raise NoiseUnavailable("no weights have been published for this run yet")
    try:
        weights = decode(payload, expect=PolicyWeights)
    except ProtocolError as error:
        raise NoiseUnavailable(f"the latest weights do not decode: {error}") from None
    shape = noise_shape(weights, algorithm)
    replay = services.noise if services.noise is not None else NoiseReplay()
    standard = replay.draw(
        (run_id, worker.slot), worker.noise_seed, worker.noise_resamples, (shape.noise_dim, shape.action_dim)
    )
    matrix = None if standard is None else (standard * shape.sigma).astype(np.float32)
    return NoiseOut(
        strategy=strategy,
        seed=worker.noise_seed,
        resample_count=worker.noise_resamples,
        latent_dim=shape.noise_dim,
        action_dim=shape.action_dim,
        weights_version=shape.weights_version,
        sigma=shape.sigma.astype(float).tolist(),
        exploration_matrix=None if matrix is None else matrix.astype(float).tolist(),
    )


@router.get("/{slot}/noise", response_model=NoiseOut, responses={**ERRORS, **responses(409)})
def worker_noise(
    run_id: RunId, slot: Slot, services: ServicesDep, db: DbDep, principal: PrincipalDep
) -> NoiseOut:
    """The worker's current exploration matrix, recomputed from its recorded noise stream (seed and
    resample count from its latest episode report) and sigma from the latest published log_std."""
    run = readable_run(principal, db, run_id, robot_allowed=True)
    worker = _training_worker_or_409(db, run_id, slot)
    spec = RunSpec.from_stored(run.spec)
    try:
        return _noise(services, run_id, worker, spec.exploration_name, spec.algorithm)
    except NoiseUnavailable as error:
        raise HTTPException(409, detail=str(error)) from None
