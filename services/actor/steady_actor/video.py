"""`steady-actor --video-dir DIR`: the evaluation episodes, rendered to MP4 as RL Zoo's
`record_video` does, one file per episode.

The env must render `rgb_array` frames (`render_mode="rgb_array"`, which steady-actor asks a
gymnasium id for when this is on; a factory must make it so). During a deterministic episode the
control loop renders one frame at the reset and one after each step; a writer thread encodes each
ended episode with ffmpeg (H.264, yuv420p, at the env's `render_fps`, else the control rate, else 30)
to `DIR/eval-{STEP}-{ACTOR}-{N}.mp4` (STEP: the evaluation point, zero-padded; N: this actor's
evaluation episodes so far), written under a temporary name and renamed when complete, so a reader
never sees half a file. Training episodes are never rendered. An env whose render() returns no
RGB frame turns recording off with one warning; at most `MAX_FRAMES` frames are kept per episode.
imageio-ffmpeg (with its own ffmpeg) is the robot's `video` extra.
"""

from __future__ import annotations

import logging
import queue
import threading
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

MAX_FRAMES = 3000
"""Frames kept per episode (100 s at 30 fps); later ones are dropped (and counted)."""


class EvaluationVideos:
    """Collects the frames of each evaluation episode; a writer thread encodes them."""

    def __init__(self, directory: Path, actor_id: str, fps: float) -> None:
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise ValueError("--video-dir needs imageio-ffmpeg: pip install 'steady-actor[video]'") from None
        directory.mkdir(parents=True, exist_ok=True)
        self.directory = directory
        self.actor_id = actor_id
        self.fps = fps if fps > 0 else 30.0
        self.enabled = True
        self.written: list[str] = []
        self.write_errors = 0
        self.frames_dropped = 0
        self._frames: list[np.ndarray] | None = None
        self._episodes = 0
        self._queue: queue.Queue[tuple[str, list[np.ndarray]] | None] = queue.Queue()
        self._writer = threading.Thread(target=self._write_loop, name="evaluation-videos", daemon=True)
        self._writer.start()

    def begin(self) -> None:
        """An evaluation episode starts (its first frame comes with `frame`)."""
        self._frames = [] if self.enabled else None

    def frame(self, env: Any) -> None:
        """Render the env's current frame into the open episode (nothing when none is open)."""
        frames = self._frames
        if frames is None:
            return
        if len(frames) >= MAX_FRAMES:
            self.frames_dropped += 1
            return
        try:
            image = env.render()
        except Exception as error:  # a robot that cannot render must not end the evaluation
            self._disable(f"render() failed: {error!r}")
            return
        array = np.asarray(image) if image is not None else None
        if (
            array is None
            or array.ndim != 3
            or array.shape[2] != 3
            or array.dtype != np.uint8
            or array.size == 0
        ):
            self._disable(
                f"render() returned {None if array is None else (array.shape, str(array.dtype))}, not an RGB "
                "uint8 frame (make the env with render_mode='rgb_array')"
            )
            return
        if frames and array.shape != frames[0].shape:
            self.frames_dropped += 1
            return
        frames.append(np.ascontiguousarray(array))

    def end(self, point: int) -> None:
        """The evaluation episode of evaluation point `point` ended: encode it."""
        frames, self._frames = self._frames, None
        if not frames:
            return
        self._episodes += 1
        name = f"eval-{point:012d}-{self.actor_id}-{self._episodes}.mp4"
        self._queue.put((name, frames))

    def close(self, timeout_s: float = 60.0) -> None:
        """Encode what is queued, then stop the writer."""
        self._queue.put(None)
        self._writer.join(timeout_s)

    def _disable(self, why: str) -> None:
        if self.enabled:
            log.warning("evaluation videos off: %s", why)
        self.enabled = False
        self._frames = None

    def _write_loop(self) -> None:
        import imageio_ffmpeg

        while (item := self._queue.get()) is not None:
            name, frames = item
            final = self.directory / name
            partial = self.directory / f".{name}.part.mp4"
            height, width = frames[0].shape[:2]
            try:
                writer = imageio_ffmpeg.write_frames(
                    str(partial),
                    (width, height),
                    fps=self.fps,
                    codec="libx264",
                    pix_fmt_out="yuv420p",
                    macro_block_size=2,
                    ffmpeg_log_level="error",
                )
                writer.send(None)
                for frame in frames:
                    writer.send(frame)
                writer.close()
                partial.replace(final)
                self.written.append(name)
            except Exception:  # a full disk or a broken ffmpeg must not end the robot's run
                self.write_errors += 1
                log.exception("could not write the evaluation video %s", final)
                partial.unlink(missing_ok=True)
