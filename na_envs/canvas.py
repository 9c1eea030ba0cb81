"""A tiny numpy raster canvas for headless ``rgb_array`` rendering (no display, no pygame)."""
from __future__ import annotations

import numpy as np

BLUE = (60, 90, 200)
GREEN = (60, 170, 80)
RED = (210, 50, 40)
GREY = (150, 150, 150)
BLACK = (20, 20, 20)


class Canvas:
    """An (height, width, 3) uint8 image over the world window ``xlim x ylim`` (y up)."""

    def __init__(self, width: int, height: int, xlim, ylim, background=(255, 255, 255)):
        self.image = np.empty((height, width, 3), dtype=np.uint8)
        self.image[:] = background
        xs = xlim[0] + (np.arange(width) + 0.5) * (xlim[1] - xlim[0]) / width
        ys = ylim[1] - (np.arange(height) + 0.5) * (ylim[1] - ylim[0]) / height
        self._x, self._y = np.meshgrid(xs, ys)
        self._xlim, self._ylim = tuple(xlim), tuple(ylim)

    def fill(self, mask: np.ndarray, color) -> None:
        self.image[mask] = color

    def halfspaces(self, A: np.ndarray, b: np.ndarray, color) -> None:
        """Fill ``{p : A p <= b}`` for a 2-column A."""
        mask = np.ones(self._x.shape, dtype=bool)
        for (a0, a1), bi in zip(np.asarray(A), np.asarray(b)):
            mask &= a0 * self._x + a1 * self._y <= bi
        self.fill(mask, color)

    def box(self, low, high, color) -> None:
        self.fill((self._x >= low[0]) & (self._x <= high[0]) & (self._y >= low[1]) & (self._y <= high[1]), color)

    def disk(self, centre, radius: float, color) -> None:
        self.fill((self._x - centre[0]) ** 2 + (self._y - centre[1]) ** 2 <= radius ** 2, color)

    def segment(self, p, q, width: float, color) -> None:
        p, q = np.asarray(p, dtype=float), np.asarray(q, dtype=float)
        d = q - p
        t = ((self._x - p[0]) * d[0] + (self._y - p[1]) * d[1]) / max(float(d @ d), 1e-18)
        t = np.clip(t, 0.0, 1.0)
        dist2 = (self._x - p[0] - t * d[0]) ** 2 + (self._y - p[1] - t * d[1]) ** 2
        self.fill(dist2 <= (0.5 * width) ** 2, color)

    def dots(self, points, color) -> None:
        """Set the pixels under world points (an (N, 2) array), e.g. a trajectory trace."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        h, w = self._x.shape
        col = np.floor((points[:, 0] - self._xlim[0]) / (self._xlim[1] - self._xlim[0]) * w).astype(int)
        row = np.floor((self._ylim[1] - points[:, 1]) / (self._ylim[1] - self._ylim[0]) * h).astype(int)
        keep = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        self.image[row[keep], col[keep]] = color
