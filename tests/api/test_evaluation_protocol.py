"""Which episodes count for an evaluation point (`steady_api.evaluations.Protocol`): a periodic point
its `eval.episodes`, the final evaluation's point its `eval.final_episodes` (unless the final step is
a periodic point: the evaluation actors' evaluation there is the final one)."""

from __future__ import annotations

import pytest
from steady_api.evaluations import Protocol


@pytest.mark.parametrize(
    "protocol, step, expected",
    [
        (Protocol(every_steps=400, episodes=2, final_episodes=10), 400, 2),
        (Protocol(every_steps=400, episodes=2, final_episodes=10), 1000, 10),  # a budget of 1000
        (Protocol(every_steps=400, episodes=2, final_episodes=10), 1200, 2),  # the periodic point is final
        (Protocol(every_steps=400, episodes=2, final_episodes=10), 530, 10),  # a stop at 530
        (Protocol(every_steps=0, episodes=5, final_episodes=10), 1000, 10),  # only the final
        (Protocol(every_steps=400, episodes=2, final_episodes=0), 1000, 2),  # no final one
    ],
)
def test_a_point_counts_the_episodes_of_its_kind(protocol: Protocol, step: int, expected: int) -> None:
    assert protocol.episodes_at(step) == expected
