"""Episode lengths span batches, per actor and incarnation, and survive a checkpoint."""

import numpy as np
from steady_learner.sac.episode_steps import EpisodeSteps
from steady_shared.protocol.messages import TransitionBatch


def batch(terminated: list[bool], incarnation: int = 0, actor: str = "a0") -> TransitionBatch:
    n = len(terminated)
    return TransitionBatch(
        run_id="run",
        actor_id=actor,
        seq=0,
        policy_version=-1,
        observations=np.zeros((n, 1), np.float32),
        actions=np.zeros((n, 1), np.float32),
        rewards=np.zeros(n, np.float32),
        next_observations=np.zeros((n, 1), np.float32),
        terminated=np.array(terminated),
        truncated=np.zeros(n, bool),
        incarnation=incarnation,
    )


def test_lengths_span_batches_and_restart_with_a_new_incarnation() -> None:
    steps = EpisodeSteps()
    assert steps.lengths(batch([False, False, True, False])) == [3]
    assert steps.lengths(batch([False, True, False, True])) == [3, 2]
    assert steps.lengths(batch([False, False])) == []
    restored = EpisodeSteps()
    restored.restore(steps.to_dict())
    assert restored.lengths(batch([True])) == [3]
    assert restored.lengths(batch([False, True], incarnation=4)) == [2]  # counts from 0 again


def test_only_the_taken_part_of_a_batch_counts() -> None:
    steps = EpisodeSteps()
    assert steps.lengths(batch([False, True, False, True]), take=2) == [2]
