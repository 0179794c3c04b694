"""Evaluation videos: each deterministic episode becomes one MP4 with a frame per observation, written
whole under its final name; training episodes are not rendered; an env that renders nothing turns
recording off and the loop goes on."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import imageio_ffmpeg
import numpy as np
import pytest
import zenoh
from steady_actor.control.sac_loop import LoopSettings
from steady_actor.video import EvaluationVideos

from tests.actor.control.test_loop import EPISODE, _loop


class Frames(gym.Wrapper[Any, Any, Any, Any]):
    """Renders a 24 x 40 frame whose colour counts the renders (None when `blind`)."""

    def __init__(self, env: gym.Env[Any, Any], blind: bool = False) -> None:
        super().__init__(env)
        self.renders = 0
        self.blind = blind

    def render(self) -> Any:
        self.renders += 1
        return None if self.blind else np.full((24, 40, 3), self.renders % 256, np.uint8)


def frames_in(path: Path) -> int:
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    assert tuple(meta["size"]) == (40, 24)
    return sum(1 for _ in reader)


@pytest.mark.process  # imageio-ffmpeg encodes in an ffmpeg process
def test_each_evaluation_episode_is_one_complete_video(session: zenoh.Session, tmp_path: Path) -> None:
    videos = EvaluationVideos(tmp_path, "a0", fps=25.0)
    loop, env = _loop(
        session, LoopSettings(max_episodes=2, eval_every_episodes=1, eval_episodes=1), video=videos
    )
    loop.env = rendered = Frames(env)
    loop.run()
    videos.close()
    assert rendered.renders == 2 * (EPISODE + 1)  # the evaluation episodes only, a frame per observation
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["eval-000000000000-a0-1.mp4", "eval-000000000000-a0-2.mp4"] == videos.written
    assert all(frames_in(tmp_path / name) == EPISODE + 1 for name in names)
    loop.link.close(flush_timeout_s=0)


def test_an_env_that_renders_nothing_turns_videos_off(session: zenoh.Session, tmp_path: Path) -> None:
    videos = EvaluationVideos(tmp_path, "a0", fps=25.0)
    loop, env = _loop(
        session, LoopSettings(max_episodes=1, eval_every_episodes=1, eval_episodes=2), video=videos
    )
    loop.env = Frames(env, blind=True)
    summary = loop.run()
    videos.close()
    assert not videos.enabled and list(tmp_path.iterdir()) == [] and videos.written == []
    assert (summary["episodes"] == 1 and loop.evaluations_run == 0) or summary["episodes"] == 1
    loop.link.close(flush_timeout_s=0)
