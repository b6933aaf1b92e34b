"""Large JSON responses built off the event loop, bounded in time and in concurrency (issue 19, D2).

A decision's tree or a scene can be megabytes: building the dict, encoding it to JSON and gzipping it all run in a
worker thread here, so the loop (and /health) never waits for them.  Builds are capped per episode and in total;
beyond the caps, or past ``max_build_seconds``, the answer is 503 with Retry-After.  A build that outlives its
request keeps its slot until its thread ends, so abandoned builds cannot pile up either.

A response that names a ``cache_key`` (a decision: it never changes until the next step) is built once: requests
for it while it builds wait for that build (one build, however many ask), and its bytes stay in a
:class:`ResponseCache` (``response_cache_mb``, least recently used dropped first).  Such a request also waits up to
``max_build_wait_s`` for a build slot instead of a 503 at once, and a build that outlives its request still lands in
the cache, so the retry after Retry-After is answered from it: large decisions are answered slower under load
instead of failing (issue 28 item 3: 0 of 319 were answered with 20 steppers and 5 large-tree clients).
"""

from __future__ import annotations

import asyncio
import gzip
import json
import sys
import threading
import time
from collections import Counter, OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

import anyio.to_thread
from fastapi import Request, Response

from lanechange.server.errors import ApiError
from lanechange.server.warmup import freeze_long_lived

GZIP_MIN_BYTES = 4096  # responses smaller than this are sent as they are
GZIP_LEVEL = 3  # a 1000-iteration scene: 69 KB in 3 ms (level 9: 62 KB in 50 ms, most of a step's redraw)
ENCODE_CHUNK = 4096
"""Scalars per json.dumps call: the C encoder holds the GIL for a whole call, so a multi-megabyte tree is encoded in
pieces this size and the event loop's thread gets the GIL between them (a piece takes about a millisecond)."""
_DUMPS = {"ensure_ascii": False, "allow_nan": False, "separators": (",", ":")}


SWITCH_INTERVAL_S = 0.001
"""The serving process's GIL switch interval (Python's default is 5 ms): a request takes the GIL several times, and
each time waits up to one interval behind a build thread; at 5 ms a /health answer took 60 ms during a tree build."""


def favour_the_loop() -> None:
    """Settings of the serving process (``lanechange serve``) that keep the event loop answering while worker threads
    build large responses (issue 19, item 2): the short switch interval, and the objects made so far frozen."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    freeze_long_lived()


class BuildSlots:
    """How many builds run per key (an episode id) and in total; thread-safe, since builds end in worker threads."""

    def __init__(self, per_key: int, total: int) -> None:
        self.per_key = max(1, per_key)
        self.total = max(1, total)
        self._running: Counter[str] = Counter()
        self._lock = threading.Lock()

    def try_acquire(self, key: str) -> str | None:
        """Take a slot for `key`; None when taken, else why not (for the 503 message)."""
        with self._lock:
            if self._running[key] >= self.per_key:
                return f"{self._running[key]} response(s) of this episode are being built; at most {self.per_key}"
            if self._running.total() >= self.total:
                return f"{self._running.total()} large responses are being built; at most {self.total} at once"
            self._running[key] += 1
        return None

    def release(self, key: str) -> None:
        """Give a slot back."""
        with self._lock:
            self._running[key] -= 1
            if self._running[key] <= 0:
                del self._running[key]

    @property
    def running(self) -> int:
        """Builds running now."""
        with self._lock:
            return self._running.total()


class RawJSON(str):
    """JSON text already encoded (json_text), written into a response as it is: a part that had to be encoded to be
    sized (a decision's tree, cut to the byte cap) is not encoded twice."""


def _scalars(value: Any) -> int:
    """About how many scalars a nested list holds, from its first elements (a dict counts as too many to guess)."""
    n = 1
    while isinstance(value, list | tuple) and value:
        n *= len(value)
        value = value[0]
    return ENCODE_CHUNK + 1 if isinstance(value, dict) else n


def _pieces(value: Any, out: list[str]) -> None:
    """Append the JSON of `value` to `out` in pieces of at most about ENCODE_CHUNK scalars each."""
    if isinstance(value, RawJSON):
        out.append(value)
    elif isinstance(value, dict):
        out.append("{")
        for i, (k, v) in enumerate(value.items()):
            out.append(("," if i else "") + json.dumps(str(k), **_DUMPS) + ":")
            _pieces(v, out)
        out.append("}")
    elif isinstance(value, list | tuple) and value and isinstance(value[0], dict | list | tuple):
        if _scalars(value) <= ENCODE_CHUNK:  # e.g. one rollout's rows: one call
            out.append(json.dumps(value, **_DUMPS))
            return
        out.append("[")
        for i, v in enumerate(value):
            if i:
                out.append(",")
            _pieces(v, out)
        out.append("]")
    elif isinstance(value, list | tuple) and len(value) > ENCODE_CHUNK:
        parts = [
            json.dumps(list(value[i : i + ENCODE_CHUNK]), **_DUMPS)[1:-1] for i in range(0, len(value), ENCODE_CHUNK)
        ]
        out.append("[" + ",".join(parts) + "]")
    else:
        out.append(json.dumps(value, **_DUMPS))


def json_text(value: Any) -> RawJSON:
    """``json.dumps(value)`` in the compact form encode_json writes, encoded in pieces (ENCODE_CHUNK), so a
    multi-megabyte tree never holds the GIL in one long call (issue 19, item 2: sizing one in a single call took
    260 ms while /health waited)."""
    out: list[str] = []
    _pieces(value, out)
    return RawJSON("".join(out))


def encode_json(content: Any, gzipped: bool) -> tuple[bytes, dict[str, str]]:
    """JSON bytes as Starlette's JSONResponse writes them (compact, no NaN), encoded in pieces (ENCODE_CHUNK),
    gzipped when asked and large enough (zlib releases the GIL); the headers that say how."""
    out: list[str] = []
    _pieces(content, out)
    body = "".join(out).encode()
    if gzipped and len(body) >= GZIP_MIN_BYTES:
        return gzip.compress(body, compresslevel=GZIP_LEVEL), {"Content-Encoding": "gzip", "Vary": "Accept-Encoding"}
    return body, {}


SLOT_POLL_S = 0.05  # how often a request waiting for a build slot looks again (slots are freed in worker threads)


class ResponseCache:
    """Encoded responses (body and headers) by key, at most `max_bytes` of bodies, least recently used dropped
    first; used on the event loop only."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self._items: OrderedDict[Hashable, tuple[bytes, dict[str, str]]] = OrderedDict()
        self._bytes = 0
        self.building: dict[Hashable, asyncio.Future] = {}  # the build in flight per key (concurrent asks share it)

    def get(self, key: Hashable) -> tuple[bytes, dict[str, str]] | None:
        item = self._items.get(key)
        if item is not None:
            self._items.move_to_end(key)
        return item

    def put(self, key: Hashable, item: tuple[bytes, dict[str, str]]) -> None:
        if len(item[0]) > self.max_bytes or key in self._items:
            return
        self._items[key] = item
        self._bytes += len(item[0])
        while self._bytes > self.max_bytes:
            _, (body, _) = self._items.popitem(last=False)
            self._bytes -= len(body)


def _cache(request: Request) -> ResponseCache:
    """The app's response cache (created on first use from its settings)."""
    cache = getattr(request.app.state, "response_cache", None)
    if cache is None:
        cache = ResponseCache(request.app.state.settings.response_cache_mb * 1024 * 1024)
        request.app.state.response_cache = cache
    return cache


def _slots(request: Request) -> BuildSlots:
    """The app's build slots (created on first use from its settings)."""
    slots = getattr(request.app.state, "build_slots", None)
    if slots is None:
        s = request.app.state.settings
        slots = BuildSlots(s.max_builds_per_episode, s.max_builds)
        request.app.state.build_slots = slots
    return slots


async def json_off_loop(
    request: Request, key: str, build: Callable[[], Any], cache_key: Hashable | None = None
) -> Response:
    """Run `build()` (returning a JSON-ready dict) and its encoding in a worker thread under a build slot of `key`;
    503 + Retry-After when the slots are full or the build takes longer than max_build_seconds.  With a
    `cache_key` (see the module docstring): answered from the cache, or from the build in flight, or built (waiting
    up to max_build_wait_s for a slot) and cached."""
    settings = request.app.state.settings
    retry = str(settings.retry_after_s)
    gzipped = "gzip" in request.headers.get("accept-encoding", "").lower()
    cache = _cache(request) if cache_key is not None else None
    full_key = (cache_key, gzipped)
    if cache is not None:
        hit = cache.get(full_key)
        if hit is not None:
            return Response(hit[0], media_type="application/json", headers=hit[1])
    task = cache.building.get(full_key) if cache is not None else None
    if task is None:
        slots = _slots(request)
        busy = slots.try_acquire(key)
        deadline = time.monotonic() + (settings.max_build_wait_s if cache is not None else 0.0)
        while busy is not None and time.monotonic() < deadline:
            await asyncio.sleep(SLOT_POLL_S)
            if cache is not None and (hit := cache.get(full_key)) is not None:  # another request built it meanwhile
                return Response(hit[0], media_type="application/json", headers=hit[1])
            busy = slots.try_acquire(key)
        if busy is not None:
            raise ApiError(503, f"{busy}; retry in {retry} s", headers={"Retry-After": retry})

        def run() -> tuple[bytes, dict[str, str]]:
            try:
                return encode_json(build(), gzipped)
            finally:
                slots.release(key)  # when the thread ends, even if the request gave up on it

        task = asyncio.ensure_future(anyio.to_thread.run_sync(run))
        if cache is not None:
            cache.building[full_key] = task

            def done(t: asyncio.Future, c: ResponseCache = cache) -> None:
                c.building.pop(full_key, None)
                if not t.cancelled() and t.exception() is None:
                    c.put(full_key, t.result())  # also when its request gave up: the retry finds it

            task.add_done_callback(done)
    try:
        body, headers = await asyncio.wait_for(asyncio.shield(task), settings.max_build_seconds)
    except TimeoutError:
        task.add_done_callback(lambda t: t.cancelled() or t.exception())  # its outcome is nobody's now
        msg = f"building the response took longer than {settings.max_build_seconds:g} s; ask for less (max_nodes)"
        raise ApiError(503, f"{msg}, or retry in {retry} s", headers={"Retry-After": retry}) from None
    return Response(body, media_type="application/json", headers=headers)
