"""The intervention sources: the terminal's reader never blocks the loop and refuses what it cannot
read by name; MODULE:NAME loads a function or says what is missing; the experts do their task."""

from __future__ import annotations

import io
import os
import threading
import time

import gymnasium as gym
import numpy as np
import pytest
from steady_actor.intervention import experts
from steady_actor.intervention.scripted import ScriptedSource
from steady_actor.intervention.source import make_source
from steady_actor.intervention.terminal import TerminalSource

LOW, HIGH = np.array([-2.0, -1.0], np.float32), np.array([2.0, 1.0], np.float32)


def typed(*lines: str) -> tuple[TerminalSource, io.StringIO]:
    out = io.StringIO()
    source = TerminalSource(LOW, HIGH, stream=io.StringIO("".join(f"{line}\n" for line in lines)), out=out)
    assert source.done.wait(5)
    return source, out


def test_typed_actions_take_over_clipped_and_release_returns_to_the_policy() -> None:
    source = TerminalSource(LOW, HIGH, stream=io.StringIO(""), out=io.StringIO())
    assert source.done.wait(5) and source.action(np.zeros(3), 0) is None
    for line, expected in [("1.5 -3", [1.5, -1.0]), ("t", [1.5, -1.0]), ("0.25, 0.5", [0.25, 0.5])]:
        source.command(line)
        held = source.action(np.zeros(3), 0)
        assert held is not None and held.tolist() == expected, line
    source.command("r")
    assert source.action(np.zeros(3), 0) is None
    source.command("t")  # takes over with the last typed command
    held = source.action(np.zeros(3), 0)
    assert held is not None and held.tolist() == [0.25, 0.5]
    source.command("")
    assert source.action(np.zeros(3), 0) is None


@pytest.mark.parametrize(
    ("line", "why"),
    [
        ("1.0", "1 number(s) typed, the action has 2"),
        ("1 2 3", "3 number(s) typed"),
        ("left", "is not a list of numbers"),
        ("nan 0", "every number must be finite"),
        ("1e999 0", "every number must be finite"),
    ],
)
def test_a_line_it_cannot_read_changes_nothing_and_says_why(line: str, why: str) -> None:
    source, out = typed("0.5 0.5", line)
    assert source.lines_refused == 1 and why in out.getvalue()
    assert source.action(np.zeros(3), 0) is None  # the end of input released it


def test_the_loop_never_waits_for_a_line() -> None:
    read, write = os.pipe()
    with os.fdopen(read, "r") as stream, os.fdopen(write, "w") as pipe:
        source = TerminalSource(LOW, HIGH, stream=stream, out=io.StringIO())
        for _ in range(1000):  # nothing typed yet: a read in this thread would never return
            assert source.action(np.zeros(3), 0) is None
        pipe.write("1 1\n")
        pipe.flush()
        deadline = time.monotonic() + 5
        while source.action(np.zeros(3), 0) is None and time.monotonic() < deadline:
            time.sleep(0.001)
        held = source.action(np.zeros(3), 0)
        assert held is not None and held.tolist() == [1.0, 1.0]
    assert source.done.wait(5)


def test_specs_name_what_is_wrong() -> None:
    assert isinstance(
        make_source("steady_actor.intervention.experts:pendulum_catch", LOW, HIGH), ScriptedSource
    )
    for spec, needle in [
        ("joystick", "unknown source 'joystick'"),
        ("no_such_module_x:f", "cannot import no_such_module_x"),
        ("steady_actor.intervention.experts:nothing", "has no callable 'nothing'"),
        ("steady_actor.intervention.experts:MAX_TORQUE", "has no callable 'MAX_TORQUE'"),
        (":f", "expected MODULE:NAME"),
    ]:
        with pytest.raises(ValueError, match=needle):
            make_source(spec, LOW, HIGH)


def test_the_pendulum_expert_swings_up_and_the_catcher_acts_near_the_top_only() -> None:
    env = gym.make("Pendulum-v1")
    returns = []
    for seed in range(5):
        obs, _ = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(experts.pendulum_swingup(obs, 0))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    assert np.mean(returns) > -400  # a random policy scores about -1,200
    top = np.array([1.0, 0.0, 0.0], np.float32)
    bottom = np.array([-1.0, 0.0, 0.0], np.float32)
    assert experts.pendulum_catch(bottom, 0) is None
    caught = experts.pendulum_catch(np.array([np.cos(0.3), np.sin(0.3), 0.0], np.float32), 0)
    assert caught is not None and caught[0] < 0  # pushes back toward upright
    assert experts.pendulum_catch(top, 0) is not None


def test_a_scripted_source_runs_in_the_callers_thread() -> None:
    seen: list[str] = []
    source = ScriptedSource(lambda obs, step: seen.append(threading.current_thread().name) or None)
    assert source.action(np.zeros(3), 0) is None
    assert seen == [threading.current_thread().name]


def test_the_rescuer_catches_for_a_burst_then_leaves_the_policy_alone() -> None:
    rescue = experts.Rescue(burst=3, rest=2)
    top = np.array([np.cos(0.1), np.sin(0.1), 0.0], np.float32)
    bottom = np.array([-1.0, 0.0, 0.0], np.float32)
    acted = [rescue(top, step) is not None for step in range(12)]
    assert acted == [True, True, True, False, False, True, True, True, False, False, True, True]
    assert rescue(bottom, 12) is None  # far from the top: nothing to catch
    assert rescue(top, 0) is not None  # a new episode starts fresh


def test_a_callable_objects_start_episode_is_called_through_the_source() -> None:
    class Counter:
        starts = 0

        def start_episode(self) -> None:
            self.starts += 1

        def __call__(self, obs: np.ndarray, step: int) -> None:
            return None

    counter = Counter()
    source = ScriptedSource(counter)
    source.start_episode()
    source.start_episode()
    assert counter.starts == 2 and source.action(np.zeros(3), 0) is None
