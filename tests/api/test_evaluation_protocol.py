"""Which episodes count for an evaluation point (`steady_api.evaluations.Protocol`): a periodic point
its `eval.episodes`, the final evaluation's point its `eval.final_episodes`."""

from __future__ import annotations

import pytest
from steady_api.evaluations import Protocol


@pytest.mark.parametrize(
    "protocol, step, expected",
    [
        (Protocol(every_steps=400, episodes=2, final_episodes=10, budget=1000), 400, 2),
        (Protocol(every_steps=400, episodes=2, final_episodes=10, budget=1000), 1000, 10),  # the budget
        (Protocol(every_steps=400, episodes=2, final_episodes=10, budget=1200), 1200, 10),  # both at once
        (Protocol(every_steps=400, episodes=2, final_episodes=10, budget=1000), 530, 10),  # a stop at 530
        (Protocol(every_steps=0, episodes=5, final_episodes=10, budget=1000), 1000, 10),  # only the final
        (Protocol(every_steps=400, episodes=2, final_episodes=0, budget=1000), 1000, 2),  # no final one
    ],
)
def test_a_point_counts_the_episodes_of_its_kind(protocol: Protocol, step: int, expected: int) -> None:
    assert protocol.episodes_at(step) == expected
