"""The window of the Gymnasium environment's ``render_mode="human"``: core.topdown's frames shown with pygame-ce
(the optional extra ``lanechange[human]``; core.gym_env checks it is installed when the env is made).

Imported only when a human-mode env first renders, so the base install never needs pygame.  ``SDL_VIDEODRIVER=dummy``
runs it with no display (the tests do).
"""

from __future__ import annotations

import os

import numpy as np

WINDOW_TITLE = "lanechange Freeway-v0"


class Window:
    """One pygame window showing RGB frames of a fixed shape at no more than `fps` frames per second."""

    def __init__(self, shape: tuple[int, ...], fps: float) -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")  # no banner on stdout at import
        import pygame

        self._pygame = pygame
        pygame.display.init()
        pygame.display.set_caption(WINDOW_TITLE)
        height, width = shape[:2]
        self._screen = pygame.display.set_mode((width, height))
        self._clock = pygame.time.Clock()
        self._fps = fps

    def show(self, frame: np.ndarray) -> None:
        """Draw `frame` (height, width, 3 uint8), handle the window's events, keep the frame rate."""
        pg = self._pygame
        pg.event.pump()
        surface = pg.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        self._screen.blit(surface, (0, 0))
        pg.display.flip()
        self._clock.tick(self._fps)

    def frame(self) -> np.ndarray:
        """What the window shows now, (height, width, 3) uint8 (what a test compares with the env's frame)."""
        return self._pygame.surfarray.array3d(self._screen).swapaxes(0, 1)

    def close(self) -> None:
        self._pygame.display.quit()
