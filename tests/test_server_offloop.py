"""Large responses off the event loop (issue 19, D2): a decision tree with its rollouts needs the key, builds are
capped per episode (503 + Retry-After beyond), and /health answers while they build; concurrent asks for one
decision share its build and are all answered (issue 28 item 3)."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import httpx
from server_helpers import LiveServer

KEY = {"X-API-Key": "offloop-key"}
LARGE = {"max_nodes": 20000, "rollouts": "true"}


def test_large_decisions_are_keyed_capped_and_never_stall_health(tmp_path):
    env = {"LANECHANGE_API_KEY": KEY["X-API-Key"], "LANECHANGE_WARM_UP": "0"}
    with LiveServer(tmp_path / "jobs.sqlite", env=env) as server, httpx.Client(base_url=server.url, timeout=120) as c:
        body = {"planner": "pomcpow", "seed": 3, "settings": {"iterations": 300, "collect_tree": True,
                                                                "collect_rollouts": True}}  # fmt: skip
        ep = c.post("/api/episodes", json=body, headers=KEY).json()["id"]
        assert c.post(f"/api/episodes/{ep}/step", json={"n": 1}, headers=KEY).status_code == 200
        url = f"/api/episodes/{ep}/decision"
        refused = c.get(url, params=LARGE)
        assert refused.status_code == 401 and "X-API-Key" in refused.json()["detail"]
        assert c.get(url).status_code == 200  # the default, small tree is a cheap read
        with ThreadPoolExecutor(6) as pool:  # at once, before any is built: one build, six answers (not 1 + 5 503s)
            first = list(pool.map(lambda _: c.get(url, params=LARGE, headers=KEY), range(6)))
        assert [r.status_code for r in first] == [200] * 6 and len({r.content for r in first}) == 1
        one = c.get(url, params=LARGE, headers={**KEY, "Accept-Encoding": "gzip"})
        assert one.status_code == 200 and one.headers["content-encoding"] == "gzip"
        tree = one.json()["tree"]
        assert tree["n_nodes"] > 200 and any(k.startswith("rollout") for k in tree)
        health: list[int] = []

        def poll() -> None:
            for _ in range(20):
                health.append(c.get("/health").status_code)
                time.sleep(0.02)

        with ThreadPoolExecutor(9) as pool:
            polling = pool.submit(poll)
            answers = list(pool.map(lambda _: c.get(url, params=LARGE, headers=KEY), range(8)))
            polling.result()
        codes = sorted(r.status_code for r in answers)
        assert set(codes) <= {200, 503} and 200 in codes, codes
        for r in answers:
            if r.status_code == 503:
                assert r.headers["retry-after"] == "5" and "at most 1" in r.json()["detail"]
            else:
                assert r.json()["tree"]["n_nodes"] == tree["n_nodes"]
        assert health == [200] * 20


def test_encoding_in_pieces_writes_what_json_dumps_writes():
    """server.offloop encodes large trees in pieces (the GIL is free between them): byte for byte the same JSON."""
    import gzip
    import json

    from lanechange.server.offloop import ENCODE_CHUNK, encode_json

    big = list(range(3 * ENCODE_CHUNK + 5))
    for value in ({"a": big, "b": {"c": [[1.5, 2], [3, 4]], "d": None, "e": "é"}, "f": [], "g": [{}]}, [], [[]], {}):
        body, headers = encode_json(value, gzipped=False)
        assert body == json.dumps(value, ensure_ascii=False, allow_nan=False, separators=(",", ":")).encode()
        assert headers == {}
    zipped, headers = encode_json({"a": big}, gzipped=True)
    assert headers["Content-Encoding"] == "gzip" and json.loads(gzip.decompress(zipped)) == {"a": big}
