"""`steady-actor --video-dir DIR`: the evaluation episodes, rendered to MP4 as RL Zoo's
`record_video` does, one file per episode.

The env must render `rgb_array` frames (`render_mode="rgb_array"`, which steady-actor asks a
gymnasium id for when this is on; a factory must make it so). During a deterministic episode the
control loop renders one frame at the reset and one after each step and queues it; a writer thread
streams the frames to ffmpeg (H.264, yuv420p, at the env's `render_fps`, else the control rate, else
30) as they come, to `DIR/eval-{STEP}-{ACTOR}-{N}.mp4` (STEP: the evaluation point, zero-padded; N:
this actor's evaluation episodes so far), written under a temporary name and renamed when complete,
so a reader never sees half a file. At most `QUEUED_FRAMES` frames wait for the encoder (a frame
beyond them is dropped and counted: memory stays bounded and the loop never waits for ffmpeg), and
at most `MAX_FRAMES` are kept per episode. Training episodes are never rendered. An env whose
render() returns no RGB frame turns recording off with one warning.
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
QUEUED_FRAMES = 256
"""Frames waiting for the encoder at most; a frame beyond them is dropped (counted), so memory stays
bounded and the control loop never waits for ffmpeg."""


class EvaluationVideos:
    """Hands the frames of each evaluation episode to a writer thread, which streams them to ffmpeg."""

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
        self._open = False
        self._frames = 0
        self._shape: tuple[int, ...] | None = None
        self._episodes = 0
        self._queue: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=QUEUED_FRAMES + 8)
        self._writer = threading.Thread(target=self._write_loop, name="evaluation-videos", daemon=True)
        self._writer.start()

    def begin(self) -> None:
        """An evaluation episode starts (its first frame comes with `frame`)."""
        if not self.enabled:
            return
        self._open, self._frames, self._shape = True, 0, None
        self._queue.put(("open", None))

    def frame(self, env: Any) -> None:
        """Render the env's current frame into the open episode (nothing when none is open)."""
        if not self._open:
            return
        if self._frames >= MAX_FRAMES or self._queue.qsize() >= QUEUED_FRAMES:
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
        if self._shape is not None and array.shape != self._shape:
            self.frames_dropped += 1
            return
        self._shape = array.shape
        self._frames += 1
        self._queue.put(("frame", np.ascontiguousarray(array).copy()))

    def end(self, point: int) -> None:
        """The evaluation episode of evaluation point `point` ended: finish its file."""
        if not self._open:
            return
        self._open = False
        self._episodes += 1
        self._queue.put(("close", f"eval-{point:012d}-{self.actor_id}-{self._episodes}.mp4"))

    def close(self, timeout_s: float = 60.0) -> None:
        """Finish what is queued, then stop the writer."""
        if self._open:
            self._open = False
            self._queue.put(("drop", None))
        self._queue.put(("stop", None))
        self._writer.join(timeout_s)

    def _disable(self, why: str) -> None:
        if self.enabled:
            log.warning("evaluation videos off: %s", why)
        self.enabled = False
        if self._open:
            self._open = False
            self._queue.put(("drop", None))

    def _write_loop(self) -> None:
        import imageio_ffmpeg

        partial = self.directory / f".eval-{self.actor_id}.part.mp4"
        writer: Any = None
        failed = False
        while True:
            kind, item = self._queue.get()
            try:
                if kind == "open":
                    writer, failed = None, False
                elif kind == "frame" and not failed:
                    if writer is None:
                        height, width = item.shape[:2]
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
                    writer.send(item)
                elif kind == "close" and writer is not None and not failed:
                    writer.close()
                    writer = None
                    partial.replace(self.directory / item)
                    self.written.append(item)
                elif kind in ("drop", "stop"):
                    if writer is not None:
                        writer.close()
                        writer = None
                    partial.unlink(missing_ok=True)
                    if kind == "stop":
                        return
            except Exception:  # a full disk or a broken ffmpeg must not end the robot's run
                self.write_errors += 1
                failed = True
                log.exception("could not write an evaluation video in %s", self.directory)
                partial.unlink(missing_ok=True)
