"""Evaluation actors through the api: registering with role eval takes no training slot and no noise
stream, the actor is started with `--role eval`, its steps stay out of the run's step count, and
`GET /runs/{id}/evaluations` groups its deterministic episodes into evaluation points as the learner
does (each point's first eval.episodes)."""

from __future__ import annotations

import time
from typing import Any

import httpx
import numpy as np
import pytest
from steady_actor.main import build_parser as actor_parser
from steady_actor.register import RegistrationError, assignment_args, validate_argv
from steady_api.routers.workers import EVALUATORS_PER_RUN, env_seed

from .conftest import ApiServer, ZenohPeer, make_run, make_token, wait_until


@pytest.fixture(scope="module")
def api(shared_api: ApiServer) -> ApiServer:
    return shared_api


def register(client: httpx.Client, run_id: str, **body: Any) -> httpx.Response:
    return client.post(f"/api/v1/runs/{run_id}/workers/register", json=body)


def get(client: httpx.Client, path: str, **params: Any) -> Any:
    response = client.get(path, params=params)
    assert response.status_code == 200, response.text
    return response.json()


def test_an_evaluator_takes_no_training_slot_and_no_noise_stream(api: ApiServer, admin: httpx.Client) -> None:
    run_id = make_run(
        admin,
        name="evaluators",
        workers=2,
        seed=5,
        sync_at_reset=True,
        eval={"every_steps": 400, "episodes": 2},
    )["id"]
    robot = make_token(admin, "robot", run_id)
    with api.client(robot) as client:
        evaluator = register(client, run_id, role="eval").json()  # before any training worker
        again = register(client, run_id, role="eval", actor_id=evaluator["actor_id"]).json()
        first, second = (register(client, run_id).json() for _ in range(2))
        full = register(client, run_id)
        wrong_role = register(client, run_id, actor_id=evaluator["actor_id"])
        as_trainer = register(client, run_id, actor_id=first["actor_id"], role="eval")
    assert (evaluator["actor_id"], evaluator["role"], evaluator["slot"], evaluator["noise_seed"]) == (
        "eval-0",
        "eval",
        2,
        0,
    )
    assert again == evaluator
    assert [(w["slot"], w["role"]) for w in (first, second)] == [(0, "train"), (1, "train")]
    assert full.status_code == 409 and "taken" in full.json()["detail"]
    assert wrong_role.status_code == 409 and "evaluation actor" in wrong_role.json()["detail"]
    assert as_trainer.status_code == 409 and "training slot" in as_trainer.json()["detail"]

    args = actor_parser().parse_args(evaluator["argv"])
    assert (args.role, args.actor_id, args.noise_seed, args.seed) == ("eval", "eval-0", None, env_seed(5, 2))
    assert not args.sync_at_reset  # an evaluation actor never waits for its own data
    trainer = actor_parser().parse_args(first["argv"])
    assert (trainer.role, trainer.noise_seed, trainer.sync_at_reset) == ("train", first["noise_seed"], True)

    listed = get(admin, f"/api/v1/runs/{run_id}/workers")
    assert [(w["slot"], w["actor_id"], w["role"]) for w in listed] == [
        (0, first["actor_id"], "train"),
        (1, second["actor_id"], "train"),
        (2, "eval-0", "eval"),
    ]
    for path in ("reseed", "noise"):  # an evaluator has no noise stream
        call = admin.post if path == "reseed" else admin.get
        answer = call(f"/api/v1/runs/{run_id}/workers/2/{path}")
        assert answer.status_code == 409 and "evaluation actor eval-0" in answer.json()["detail"]


def test_evaluators_only_in_runs_that_evaluate_and_at_most_a_few(api: ApiServer, admin: httpx.Client) -> None:
    plain = make_run(admin, name="no-eval", workers=1)["id"]
    refused = register(admin, plain, role="eval")
    assert refused.status_code == 409 and "eval.every_steps is 0" in refused.json()["detail"]
    bad = register(admin, plain, role="judge")
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "role"]

    run_id = make_run(admin, name="many-evals", workers=1, eval={"every_steps": 100})["id"]
    made = [register(admin, run_id, role="eval").json() for _ in range(EVALUATORS_PER_RUN)]
    assert [e["actor_id"] for e in made] == [f"eval-{n}" for n in range(EVALUATORS_PER_RUN)]
    assert [e["slot"] for e in made] == list(range(1, EVALUATORS_PER_RUN + 1))
    extra = register(admin, run_id, role="eval")
    assert extra.status_code == 409 and "evaluation actors" in extra.json()["detail"]
    assert register(admin, run_id, role="eval", actor_id="eval-1").json()["slot"] == 2  # takes its place
    assert register(admin, run_id).json()["slot"] == 0  # the training slot is still free


def test_the_actor_side_registers_as_an_evaluator(api: ApiServer, admin: httpx.Client) -> None:
    run_id = make_run(admin, name="actor-eval", workers=1, eval={"every_steps": 100})["id"]
    robot = make_token(admin, "robot", run_id)
    argv = assignment_args(api.url, robot, run_id, actor_id="bench-eval", role="eval")
    args = actor_parser().parse_args(argv)
    assert (args.role, args.actor_id, args.noise_seed) == ("eval", "bench-eval", None)
    # the robot asked for a role: an assignment for another one is refused
    with pytest.raises(RegistrationError, match="asked for role 'eval'"):
        validate_argv(["--run-id", run_id, "--actor-id", "a", "--env", "Pendulum-v1"], run_id, role="eval")
    with pytest.raises(RegistrationError, match="asked for role 'train'"):
        validate_argv(["--run-id", run_id, "--actor-id", "a", "--env", "E-v1", "--role", "eval"], run_id)


def test_evaluation_points_and_the_run_step_leave_the_evaluator_out(
    api: ApiServer, admin: httpx.Client
) -> None:
    run_id = make_run(admin, name="eval-points", workers=1, eval={"every_steps": 400, "episodes": 2})["id"]
    admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
    trainer = register(admin, run_id, actor_id="arm").json()
    evaluator = register(admin, run_id, role="eval").json()["actor_id"]
    peer = ZenohPeer(api, run_id)
    returns = {400: [-900.0, -700.0, -1.0], 800: [-300.0]}  # the third at 400 is past the point's two
    try:
        time.sleep(0.3)
        peer.episode(trainer["actor_id"])  # steps_total 200
        total = 0
        for point, values in returns.items():
            for value in values:
                total += 200
                peer.episode(
                    evaluator,
                    deterministic=True,
                    eval_at_step=point,
                    episode_return=value,
                    continuity_cost=0.25,
                    mean_abs_action_diff=0.5,
                    steps_total=total,
                )
        peer.episode(trainer["actor_id"])  # steps_total 400
        path = f"/api/v1/runs/{run_id}"
        wait_until(lambda: get(admin, f"{path}/episodes")["total"] == 6, 10, "six episodes")
    finally:
        peer.close()
    training = get(admin, f"{path}/episodes", deterministic=False)["items"]
    assert [e["run_step"] for e in training] == [200, 400]  # the evaluator's 800 steps are not the run's
    workers = {w["actor_id"]: w for w in get(admin, f"{path}/workers")}
    assert workers[evaluator]["episodes"] == 4 and workers[evaluator]["noise_seed"] == 0
    assert workers["arm"]["episodes"] == 2

    page = get(admin, f"{path}/evaluations")
    assert page["total"] == 2 and [p["num_timesteps"] for p in page["items"]] == [400, 800]
    done, running = page["items"]
    assert (done["episodes"], done["complete"], running["episodes"], running["complete"]) == (
        2,
        True,
        1,
        False,
    )
    assert done["mean_return"] == pytest.approx(-800.0)
    assert done["std_return"] == pytest.approx(float(np.std([-900.0, -700.0])))
    assert done["mean_continuity_cost"] == pytest.approx(0.25) and done["mean_abs_action_diff"] == 0.5
    assert get(admin, f"{path}/evaluations", offset=1)["items"] == [running]
    series = get(admin, f"{path}/metrics", names="eval/return")["series"]["eval/return"]
    assert [step for step, _ in series] == [400.0, 400.0, 400.0, 800.0]  # the dashboard's eval curve


def test_the_final_evaluation_point_counts_its_own_number_of_episodes(
    api: ApiServer, admin: httpx.Client
) -> None:
    run_id = make_run(
        admin,
        name="final-eval",
        workers=1,
        total_timesteps=1000,
        eval={"every_steps": 400, "episodes": 2, "final_episodes": 3},
    )["id"]
    admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
    trainer = register(admin, run_id, actor_id="arm").json()["actor_id"]
    peer = ZenohPeer(api, run_id)
    try:
        time.sleep(0.3)
        for point, value in ((400, -500.0), (400, -300.0), (1000, -100.0), (1000, -200.0), (1000, -300.0)):
            peer.episode(trainer, deterministic=True, eval_at_step=point, episode_return=value)
        path = f"/api/v1/runs/{run_id}"
        wait_until(lambda: get(admin, f"{path}/episodes")["total"] == 5, 10, "five episodes")
    finally:
        peer.close()
    points = {p["num_timesteps"]: p for p in get(admin, f"{path}/evaluations")["items"]}
    assert (points[400]["episodes"], points[400]["complete"]) == (2, True)
    assert (points[1000]["episodes"], points[1000]["complete"]) == (3, True)  # the final: 3, not 2
    assert points[1000]["mean_return"] == pytest.approx(-200.0)


def test_episodes_cut_short_are_stored_but_kept_out_of_curves_and_evaluations(
    api: ApiServer, admin: httpx.Client
) -> None:
    run_id = make_run(admin, name="cut", workers=1, eval={"every_steps": 400, "episodes": 1})["id"]
    admin.post(f"/api/v1/runs/{run_id}/start").raise_for_status()
    trainer = register(admin, run_id, actor_id="arm").json()["actor_id"]
    peer = ZenohPeer(api, run_id)
    try:
        time.sleep(0.3)
        peer.episode(trainer, episode_return=-100.0, steps_total=200)
        peer.episode(trainer, episode_return=-5.0, steps_total=230, cut=True)  # the stop cut it
        peer.episode(trainer, deterministic=True, eval_at_step=400, episode_return=-1.0, cut=True)
        peer.episode(trainer, deterministic=True, eval_at_step=400, episode_return=-50.0)
        path = f"/api/v1/runs/{run_id}"
        wait_until(lambda: get(admin, f"{path}/episodes")["total"] == 4, 10, "four episodes")
    finally:
        peer.close()
    stored = get(admin, f"{path}/episodes")["items"]
    assert sorted(bool(e["cut"]) for e in stored) == [False, False, True, True]
    series = get(admin, f"{path}/metrics", names="episode/return")["series"]["episode/return"]
    assert [value for _, value in series] == [-100.0]
    (point,) = get(admin, f"{path}/evaluations")["items"]
    assert (point["episodes"], point["mean_return"]) == (1, -50.0)
