"""Pictures of one episode: a strip of its key moments, or a captioned animation."""

from __future__ import annotations

from pathlib import Path

import numpy as np


class EpisodeRecorder:
    """Pictures of an episode (only when ``path`` is set): its key moments as one strip
    (``.png``), or an animation (``.gif``) with a frame every ``every`` simulation steps and one
    at each key moment, captioned with the latest moment."""

    def __init__(self, path: str | None, every: int = 24, rerun: str | None = None) -> None:
        from useek.rerun_views import EpisodeLog

        #: the episode as a Rerun recording too (``rerun``: a .rrd path), with the hand's path and the stages
        self.log = None if rerun is None else EpisodeLog(rerun, every)
        self.path = path
        self.gif = bool(path) and str(path).lower().endswith(".gif")
        self.every = every
        self.caption = "observing"
        self.frames: list[tuple[np.ndarray, str]] = []
        self._scene = None

    def attach(self, scene) -> None:
        self._scene = scene
        if self.gif:
            scene.step_hooks.append(self._tick)

    def robot(self, panda) -> None:
        """The robot whose hand the Rerun log follows."""
        if self.log is not None:
            self.log.attach(self._scene, panda.ee_pose)

    def _frame(self) -> np.ndarray:
        from useek.sim.cameras import render_rgb

        return render_rgb(self._scene.client)

    def _tick(self, steps: int) -> None:
        if steps % self.every == 0:
            self.frames.append((self._frame(), self.caption))

    def phase(self, title: str) -> None:
        """Caption the animation frames that follow."""
        self.caption = title
        if self.log is not None:
            self.log.stage(title)

    def snap(self, scene, title: str) -> None:
        if self.log is not None:
            self.log.stage(title)
        if self.path:
            self.caption = title
            self.frames.append((self._frame(), title))

    def save(self, title: str) -> None:
        if self.log is not None:
            self.log.stage(title)
            self.log.close()
        if self.path and self.frames:
            from useek.visualization import save_gif, save_image_strip

            images, titles = zip(*self.frames)
            if self.gif:
                save_gif(list(images) + [images[-1]] * 10, list(titles) + [title] * 10, Path(self.path))
            else:
                save_image_strip(list(images), list(titles), Path(self.path), title)


__all__ = ["EpisodeRecorder"]
