"""Live episodes held in memory: an LRU map bounded by count and by memory, with one asyncio lock per episode."""

from __future__ import annotations

import asyncio
import secrets
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lanechange.core.episode import Episode
from lanechange.server.errors import not_found

SIZE_DEPTH = 8
"""How deep episode_nbytes follows attributes (Episode -> decision -> tree dict -> arrays is four levels)."""


def episode_nbytes(episode: Episode, *also: object) -> int:
    """Bytes of the numpy arrays an episode holds (state, belief particles, the last decision's tree and rollouts,
    its history) and those of `also` (the service's per-step history of it): what dominates its memory, each buffer
    counted once (views share their base, the history shares the current tree)."""
    seen: set[int] = set()
    total = 0
    stack: list[tuple[object, int]] = [(episode, 0), *((obj, 0) for obj in also if obj is not None)]
    while stack:
        obj, depth = stack.pop()
        if id(obj) in seen or depth > SIZE_DEPTH:
            continue
        seen.add(id(obj))
        if isinstance(obj, np.ndarray):
            base = obj
            while isinstance(base.base, np.ndarray):
                base = base.base
            if base is obj or id(base) not in seen:
                seen.add(id(base))
                total += base.nbytes
        elif isinstance(obj, dict):
            stack += [(v, depth + 1) for v in obj.values()]
        elif isinstance(obj, list | tuple | set | frozenset):
            stack += [(v, depth + 1) for v in obj]
        elif hasattr(obj, "__dict__") and not isinstance(obj, type):
            stack.append((vars(obj), depth + 1))
    return total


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
    nbytes: int = 0  # episode_nbytes at the last account()


class EpisodeRegistry:
    """At most `max_live` episodes holding at most `max_bytes` in all; beyond either, the least recently used are
    evicted (later requests: 404).  The episode just added or stepped is never the one evicted for its own size."""

    def __init__(self, max_live: int, max_bytes: int | None = None) -> None:
        self.max_live = max(1, int(max_live))
        self.max_bytes = max_bytes
        self._items: OrderedDict[str, LiveEpisode] = OrderedDict()
        self._guard = threading.Lock()

    @property
    def nbytes(self) -> int:
        """Memory of the live episodes at their last accounting."""
        with self._guard:
            return sum(e.nbytes for e in self._items.values())

    def account(self, live: LiveEpisode) -> list[str]:
        """Re-measure `live` (after a step) and evict least recently used others while over max_bytes; the ids."""
        live.nbytes = episode_nbytes(live.episode, live.history)
        evicted: list[str] = []
        if self.max_bytes is None:
            return evicted
        with self._guard:
            total = sum(e.nbytes for e in self._items.values())
            for old_id in list(self._items):
                if total <= self.max_bytes:
                    break
                if old_id == live.id:
                    continue
                total -= self._items.pop(old_id).nbytes
                evicted.append(old_id)
        return evicted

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
        return live, evicted + self.account(live)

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
