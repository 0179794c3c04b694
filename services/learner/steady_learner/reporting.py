"""What the learner makes of episode reports: the records on disk, SB3's episode info, and the
rollout/actor/eval/lead metrics of status messages and the summary. Training returns are over
complete episodes only (those the env ended); a cut one is counted in `rollout/cut_episodes`. The
intervention rate (`rollout/intervention_rate`, HIL-SERL's health figure) is the share of the recent
training episodes' steps an intervention source commanded, cut episodes included."""

from __future__ import annotations

import logging
from collections import deque

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from steady_shared.protocol.messages import EpisodeReport

from steady_learner.records import EpisodeRecords

log = logging.getLogger(__name__)

RECENT_REPORTS = 100
"""Training episodes the rollout/* means are taken over."""


def _rate(episodes: deque[tuple[int, int]] | list[tuple[int, int]]) -> float:
    """Intervened steps over all steps of `episodes` ((intervened, length) pairs)."""
    return sum(i for i, _ in episodes) / max(sum(n for _, n in episodes), 1)


class EpisodeStats:
    """Recent training episodes and the latest evaluation episode, over the run's `EpisodeRecords`."""

    def __init__(self, records: EpisodeRecords) -> None:
        self.records = records
        self._recent: deque[EpisodeReport] = deque(maxlen=RECENT_REPORTS)
        self._last_eval: EpisodeReport | None = None
        self.cut_episodes = 0
        """Training episodes that a stop, pause, estop, step limit or non-finite input cut short:
        recorded, but kept out of the returns."""
        self._lead_wait_s: dict[str, float] = {}
        """Per actor, the time it has waited for training credit (its latest report's)."""
        self._lead_steps = 0
        self._intervened: deque[tuple[int, int]] = deque(maxlen=RECENT_REPORTS)
        """(intervened steps, length) of the recent training episodes, cut ones included."""

    def add(self, report: EpisodeReport, model: BaseAlgorithm) -> bool:
        """Record one report (logging a completed evaluation point, feeding SB3's logger and episode
        info); True if it was a training episode."""
        evaluation = self.records.add(report)
        if evaluation is not None:
            log.info(
                "evaluation at %d steps: return %.2f +/- %.2f over %d episodes, continuity cost %.3f",
                evaluation["num_timesteps"],
                evaluation["mean_return"],
                evaluation["std_return"],
                evaluation["episodes"],
                evaluation["mean_continuity_cost"],
            )
        if report.deterministic:
            self._last_eval = report
            model.logger.record("eval/mean_reward", report.episode_return)
            model.logger.record("eval/continuity_cost", report.continuity_cost)
            return False
        self._lead_wait_s[report.actor_id] = report.lead_wait_s
        self._lead_steps = max(self._lead_steps, report.lead_steps)
        self._intervened.append((report.intervened_steps, report.length))
        if report.cut:
            self.cut_episodes += 1
            return True
        assert model.ep_info_buffer is not None
        model.ep_info_buffer.append({"r": report.episode_return, "l": report.length})
        self._recent.append(report)
        return True

    def metrics(self) -> dict[str, float]:
        reports = list(self._recent)
        metrics: dict[str, float] = {
            "rollout/cut_episodes": float(self.cut_episodes),
            "lead/actor_wait_s": float(sum(self._lead_wait_s.values())),
            "lead/max_steps": float(self._lead_steps),
        }
        if self._intervened:
            metrics["rollout/intervention_rate"] = _rate(self._intervened)
            metrics["rollout/intervention_rate_last10"] = _rate(list(self._intervened)[-10:])
        if reports:
            metrics["rollout/ep_rew_mean"] = float(np.mean([r.episode_return for r in reports]))
            metrics["rollout/ep_rew_last10"] = float(np.mean([r.episode_return for r in reports[-10:]]))
            metrics["rollout/continuity_cost_last10"] = float(
                np.mean([r.continuity_cost for r in reports[-10:]])
            )
            metrics["rollout/continuity_cost"] = float(np.mean([r.continuity_cost for r in reports]))
            metrics["actor/achieved_hz"] = float(np.mean([r.achieved_hz for r in reports]))
            metrics["actor/jitter_p99_ms"] = float(np.max([r.jitter_p99_ms for r in reports]))
            metrics["rollout/mean_abs_action_diff"] = float(
                np.mean([r.mean_abs_action_diff for r in reports])
            )
            metrics["rollout/reward_penalty"] = float(np.mean([r.reward_penalty for r in reports]))
        if self._last_eval is not None:
            metrics["eval/return"] = self._last_eval.episode_return
            metrics["eval/continuity_cost"] = self._last_eval.continuity_cost
            metrics["eval/mean_abs_action_diff"] = self._last_eval.mean_abs_action_diff
        return metrics
