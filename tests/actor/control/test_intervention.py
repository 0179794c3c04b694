"""Interventions in the SAC control loop: the source's action is what the robot gets, flagged in the
batches (only for a learner that takes the flag), counted in reports, kept out of the continuity
cost; a source that fails or answers garbage holds the safe action; evaluation never asks it."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import zenoh
from steady_actor.control.sac_loop import LoopSettings
from steady_shared.continuity import ContinuityMeter
from steady_shared.protocol.messages import EpisodeReport, TransitionBatch

from tests.actor.control.test_loop import EPISODE, _loop

TAKEN = range(2, 6)
"""Steps of each episode the scripted person commands."""


class Person:
    """Commands `value` at the steps of `TAKEN` and remembers what it was shown."""

    name = "person"

    def __init__(self, value: Any = 9.0) -> None:
        self.value = value
        self.asked: list[tuple[int, np.ndarray]] = []

    def action(self, obs: np.ndarray, step: int) -> Any:
        self.asked.append((step, obs.copy()))
        return np.array([self.value], np.float32) if step in TAKEN else None


def collect(loop: Any) -> list[Any]:
    sent: list[Any] = []
    loop.link.send = sent.append
    return sent


def test_the_source_commands_the_robot_and_every_commanded_step_is_flagged(session: zenoh.Session) -> None:
    person = Person(9.0)  # beyond the bounds: clipped to 2.0
    loop, env = _loop(session, LoopSettings(max_episodes=2, batch_size=5), intervention=person)
    sent = collect(loop)
    summary = loop.run()
    for index, action in enumerate(env.actions):
        if index % EPISODE in TAKEN:
            np.testing.assert_array_equal(action, [2.0])
        else:
            assert abs(float(action[0])) <= 2.0
    batches = [m for m in sent if isinstance(m, TransitionBatch)]
    flags = np.concatenate([b.intervened_mask for b in batches])
    assert flags.tolist() == [step % EPISODE in TAKEN for step in range(2 * EPISODE)]
    assert all(b.intervened is None for b in batches if not b.intervened_mask.any())
    recorded = np.concatenate([b.actions for b in batches])
    np.testing.assert_array_equal(recorded[flags], np.full((2 * len(TAKEN), 1), 2.0, np.float32))
    reports = [m for m in sent if isinstance(m, EpisodeReport)]
    assert [r.intervened_steps for r in reports] == [len(TAKEN)] * 2
    assert summary["intervened_steps"] == 2 * len(TAKEN) and summary["takeovers"] == 2
    assert summary["intervention"] == "person"
    # asked once per training step, with the raw observation the step started from
    assert [step for step, _ in person.asked] == list(range(EPISODE)) * 2
    loop.link.close(flush_timeout_s=0)


def test_the_continuity_cost_runs_over_pairs_of_policy_steps_only(session: zenoh.Session) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=1), intervention=Person(2.0))
    sent = collect(loop)
    loop.run()
    report = next(m for m in sent if isinstance(m, EpisodeReport))
    actions = np.array(env.actions, np.float64).reshape(EPISODE, 1)
    meter = ContinuityMeter(np.array([-2.0]), np.array([2.0]))
    pairs = [(t - 1, t) for t in range(1, EPISODE) if t not in TAKEN and t - 1 not in TAKEN]
    diffs = np.array([(actions[b] - actions[a]) / 4.0 for a, b in pairs])
    assert report.continuity_cost == pytest.approx(100.0 * float(np.mean(diffs**2)), rel=1e-9)
    for t in range(EPISODE):
        meter.update(actions[t], intervened=t in TAKEN)
    assert meter.transitions == len(pairs) and report.continuity_cost == pytest.approx(meter.value, rel=1e-12)
    loop.link.close(flush_timeout_s=0)


def test_an_older_learner_gets_intervened_steps_as_ordinary_ones(session: zenoh.Session) -> None:
    loop, env = _loop(
        session, LoopSettings(max_episodes=1), intervention=Person(1.0), takes_interventions=False
    )
    sent = collect(loop)
    loop.run()
    batches = [m for m in sent if isinstance(m, TransitionBatch)]
    assert batches and all(b.intervened is None for b in batches)
    np.testing.assert_array_equal(env.actions[2], [1.0])  # the robot obeyed the person all the same
    loop.link.close(flush_timeout_s=0)


class Broken:
    def __init__(self, answer: Any) -> None:
        self.answer = answer

    def action(self, obs: np.ndarray, step: int) -> Any:
        if step < 3:
            return None
        if isinstance(self.answer, Exception):
            raise self.answer
        return self.answer


@pytest.mark.parametrize(
    "answer",
    [
        RuntimeError("gamepad unplugged"),
        np.array([np.nan], np.float32),
        np.zeros(3, np.float32),
        np.float32(3e38),
    ],
)
def test_a_failing_source_holds_the_safe_action_and_ends_the_episode(
    session: zenoh.Session, answer: Any
) -> None:
    loop, env = _loop(session, LoopSettings(max_episodes=2), intervention=Broken(answer))
    sent = collect(loop)
    summary = loop.run()
    # 3 policy steps, the safe action once, and again in the second episode: the loop lives on
    assert len(env.actions) == 2 * (3 + 1)
    np.testing.assert_array_equal(env.actions[3], [0.0])
    assert summary["non_finite_episodes"] == 2 and summary["episodes"] == 2
    assert summary["intervened_steps"] == 0
    reports = [m for m in sent if isinstance(m, EpisodeReport)]
    assert [r.length for r in reports] == [3, 3]
    loop.link.close(flush_timeout_s=0)


def test_evaluation_episodes_are_the_policys_own(session: zenoh.Session) -> None:
    person = Person(1.0)
    loop, env = _loop(
        session, LoopSettings(max_episodes=1, eval_every_episodes=1, eval_episodes=1), intervention=person
    )
    sent = collect(loop)
    loop.run()
    assert len(env.actions) == 2 * EPISODE and len(person.asked) == EPISODE
    evaluation = [m for m in sent if isinstance(m, EpisodeReport) and m.deterministic]
    assert len(evaluation) == 1 and evaluation[0].intervened_steps == 0
    loop.link.close(flush_timeout_s=0)
