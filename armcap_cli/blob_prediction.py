"""Blob prediction (paper 3.1): a constant-acceleration predictor per blob and camera, and the
search window it gives, widening after each miss until the whole image."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from armcap_cli.skin_blobs import SkinBlobs


@dataclass(frozen=True)
class Track2D:
    """One blob in one camera: its last observations and the misses since the last one."""

    frames: tuple[int, ...] = ()                    # up to three, oldest first
    uv_px: tuple[tuple[float, float], ...] = ()     # matching (u, v) centres
    misses: int = 0

    def predict(self, frame: int) -> np.ndarray | None:
        """Predicted (u, v) at `frame`: second order through the last three observations
        (constant acceleration), lower order with fewer, of the last run of consecutive
        frames; the last observation after a miss; None when there is nothing to go by.

        An observation from before a miss gives no velocity: the track was lost, and what it
        followed then may have been something else (standard 1780 at 8: the other hand at the
        image's bottom in frame 0, the hand itself from frame 4; the line through the two sent
        frame 5's window off the top of the image)."""
        if not self.frames:
            return None
        t = np.array(self.frames, dtype=np.float64)
        p = np.array(self.uv_px, dtype=np.float64)
        if frame - t[-1] > 1:
            return p[-1]  # after a miss, extrapolating a stale velocity overshoots
        gaps = np.flatnonzero(np.diff(t) != 1)
        if gaps.size:   # from the frame after the last gap on
            t, p = t[gaps[-1] + 1:], p[gaps[-1] + 1:]
        # Lagrange polynomial through the observations, evaluated at `frame`.
        out = np.zeros(2)
        for i in range(len(t)):
            wgt = 1.0
            for j in range(len(t)):
                if j != i:
                    wgt *= (frame - t[j]) / (t[i] - t[j])
            out += wgt * p[i]
        return out

    def observed(self, frame: int, uv_px: np.ndarray) -> Track2D:
        frames = (*self.frames, int(frame))[-3:]
        uv = (*self.uv_px, (float(uv_px[0]), float(uv_px[1])))[-3:]
        return Track2D(frames, uv, 0)

    def missed(self, *, forget_after: int) -> Track2D:
        """One more miss; after `forget_after` misses the track starts afresh (whole image),
        and so does one seen in a single frame: a find the next frame does not confirm is no
        track to search about (standard 1780 at 8: the other hand at the image's bottom, taken
        in frame 0 with nothing to go by, kept the hand's window there for three frames)."""
        if self.misses + 1 >= forget_after or len(self.frames) == 1:
            return Track2D()
        return Track2D(self.frames, self.uv_px, self.misses + 1)


def search_window(track: Track2D, frame: int, image_size_px: tuple[int, int], *,
                  margin_px: float, growth: float) -> tuple[np.ndarray | None, float]:
    """Predicted centre and window half-size (px) for a track; (None, inf) = the whole image.

    The half-size grows by `growth` per miss; once it covers the image the search is global.
    """
    centre = track.predict(frame)
    if centre is None:
        return None, np.inf
    half = margin_px * growth ** track.misses
    if half >= max(image_size_px):
        return None, np.inf
    return centre, half


def in_window(blobs: SkinBlobs, centre: np.ndarray | None, half_px: float) -> np.ndarray:
    """(B,) bool: blobs whose box meets the square window (all when there is no window)."""
    if centre is None:
        return np.ones(len(blobs), dtype=bool)
    b = blobs.bboxes_px
    return ((b[:, 0] <= centre[0] + half_px) & (b[:, 2] >= centre[0] - half_px)
            & (b[:, 1] <= centre[1] + half_px) & (b[:, 3] >= centre[1] - half_px))
