"""``reef-enjoy --record``: the frames of the episodes played, written as MP4 or GIF.

:class:`VecFrameRecorder` keeps each sub-env's ``rgb_array`` frames of the episode it plays
(the frame after the reset and after each step); :func:`write_video` writes one task's frames
with imageio: MP4 (H.264 through ``imageio-ffmpeg``) or an animated GIF (Pillow).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

__all__ = ["VIDEO_FORMATS", "VecFrameRecorder", "write_video"]

VIDEO_FORMATS = ("mp4", "gif")
"""The ``--video-format`` choices (the first is the default); each is the file's suffix."""


class VecFrameRecorder(VecEnvWrapper):
    """Keep, for each sub-env, the ``rgb_array`` frames of the episode it is playing.

    A frame is rendered after each ``reset()`` and after each step of a sub-env whose episode
    was still running (the step that ends it included), up to ``limits[i]`` frames for
    sub-env ``i``: a sub-env at its limit is not rendered. ``reset()`` starts new frame lists.
    Made for vectorised envs that play one episode per sub-env and reset
    (:class:`~reef_sb3.evaluation.episodes.SingleEpisodeVecEnv`); the sub-envs must be made
    with ``render_mode="rgb_array"``.

    :param venv: the vectorised env.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.limits = [0] * self.num_envs
        """The most frames kept per sub-env in the next episode (set before ``reset()``)."""
        self.frames: list[list[np.ndarray]] = [[] for _ in range(self.num_envs)]
        """(H, W, 3) uint8 frames of each sub-env's episode since the last ``reset()``."""
        self._running = np.zeros(self.num_envs, dtype=bool)

    def _capture(self) -> None:
        indices = [
            i
            for i in range(self.num_envs)
            if self._running[i] and len(self.frames[i]) < self.limits[i]
        ]
        if indices:
            images = self.venv.env_method("render", indices=indices)
            for i, image in zip(indices, images, strict=True):
                if image is not None:  # None: the env renders no rgb_array frames
                    self.frames[i].append(np.asarray(image, dtype=np.uint8))

    def reset(self) -> VecEnvObs:
        """Reset every sub-env and keep its first frame."""
        obs = self.venv.reset()
        self.frames = [[] for _ in range(self.num_envs)]
        self._running[:] = True
        self._capture()
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        """Step, and keep a frame of each sub-env whose episode was running."""
        obs, rewards, dones, infos = self.venv.step_wait()
        self._capture()
        self._running &= ~np.asarray(dones, dtype=bool)
        return obs, rewards, dones, infos


def write_video(
    frames: Sequence[np.ndarray],
    path: str | os.PathLike[str],
    fps: float,
    video_format: str = "mp4",
) -> Path:
    """Write ``frames`` ((H, W, 3) uint8 each) to ``path`` with imageio.

    ``"mp4"``: H.264 (``libx264``, yuv420p) through imageio's ``FFMPEG`` plugin
    (``imageio-ffmpeg``); a frame of odd height or width gets its last row or column repeated,
    since yuv420p needs even sizes. ``"gif"``: an animated GIF that loops, through Pillow.

    :param fps: frames per second (the env's ``metadata["render_fps"]``).
    :raises ValueError: no frames, an unknown format.
    """
    import imageio.v3 as iio

    if not frames:
        raise ValueError(f"no frames to write to {path}")
    if video_format not in VIDEO_FORMATS:
        raise ValueError(f"unknown video format {video_format!r}; known: {VIDEO_FORMATS}")
    video = np.stack([np.asarray(f, dtype=np.uint8) for f in frames])
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    if video_format == "mp4":
        pad = ((0, 0), (0, video.shape[1] % 2), (0, video.shape[2] % 2), (0, 0))
        iio.imwrite(
            target,
            np.pad(video, pad, mode="edge"),
            plugin="FFMPEG",
            fps=float(fps),
            codec="libx264",
            macro_block_size=2,
        )
    else:
        duration = max(int(round(1000.0 / max(float(fps), 1e-3))), 10)  # ms per frame
        iio.imwrite(target, video, plugin="pillow", duration=duration, loop=0)
    return target
