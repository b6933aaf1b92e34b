"""Live episodes held in memory: a bounded LRU map with one asyncio lock per episode."""

from __future__ import annotations

import asyncio
import secrets
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

from core.episode import Episode
from server.errors import not_found


@dataclass
class LiveEpisode:
    """One episode the service steps; `lock` serialises everything that plans or reads its mutable state."""

    id: str
    episode: Episode
    created_at: float = field(default_factory=time.time)
    last_used: float = field(default_factory=time.time)
    lock: asyncio.Lock = field(default_factory=asyncio.Lock)
    error: str | None = None  # set when the simulator or planner raised on a step: the episode cannot go on
    history: Any = None  # server.history.EpisodeHistory: the steps taken, for the inspector's time travel


class EpisodeRegistry:
    """At most `max_live` episodes; adding one beyond that evicts the least recently used (later requests: 404)."""

    def __init__(self, max_live: int) -> None:
        self.max_live = max(1, int(max_live))
        self._items: OrderedDict[str, LiveEpisode] = OrderedDict()
        self._guard = threading.Lock()

    def __len__(self) -> int:
        return len(self._items)

    def add(self, episode: Episode) -> tuple[LiveEpisode, list[str]]:
        """Register a new episode; returns it and the ids evicted to make room."""
        live = LiveEpisode(id=secrets.token_hex(8), episode=episode)
        evicted = []
        with self._guard:
            while len(self._items) >= self.max_live:
                old_id, _ = self._items.popitem(last=False)
                evicted.append(old_id)
            self._items[live.id] = live
        return live, evicted

    def get(self, episode_id: str) -> LiveEpisode:
        """The episode, marked as just used; 404 when unknown, deleted or evicted."""
        with self._guard:
            live = self._items.get(episode_id)
            if live is None:
                raise not_found("episode", episode_id)
            self._items.move_to_end(episode_id)
            live.last_used = time.time()
            return live

    def remove(self, episode_id: str) -> None:
        """Forget an episode; 404 when unknown."""
        with self._guard:
            if self._items.pop(episode_id, None) is None:
                raise not_found("episode", episode_id)

    def list(self) -> list[LiveEpisode]:
        """The live episodes, least recently used first."""
        with self._guard:
            return list(self._items.values())
