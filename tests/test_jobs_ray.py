"""The Ray executor on a real local Ray (2 CPUs) gives the same rows as the local process pool."""

from __future__ import annotations

import pytest

from lanechange.jobs.executors import LocalExecutor, RayExecutor
from lanechange.jobs.runner import JobRunner
from lanechange.jobs.spec import parse_spec
from lanechange.jobs.store import RECORD_KEYS, Store

ray = pytest.importorskip("ray")

SPEC = {"planners": ["heuristic"], "lams": [0.0, 2.0], "rhos": [0.0, 1.0], "episodes": 4, "seed": 21}
TIMING = {"mean_plan_ms", "max_plan_ms"}


def rows(store: Store, job_id: int) -> list[tuple]:
    return [(r["cell"], r["episode"], *(r[k] for k in RECORD_KEYS if k not in TIMING)) for r in store.episodes(job_id)]


def test_ray_rows_equal_local_rows(tmp_path):
    local_store, ray_store = Store(tmp_path / "local.sqlite"), Store(tmp_path / "ray.sqlite")
    with LocalExecutor(2) as ex:
        local_job = JobRunner(local_store, ex).run_job(local_store.create_job(parse_spec(SPEC)))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        ex = RayExecutor()  # uses the Ray this process started: 2 CPUs, so 2 workers
        ex.start()
        assert ex.workers == 2
        ray_job = JobRunner(ray_store, ex, task_seconds=0.01).run_job(ray_store.create_job(parse_spec(SPEC)))
        ex.close()
    finally:
        ray.shutdown()
    assert local_job["status"] == ray_job["status"] == "done" and ray_job["backend"] == "ray"
    a, b = rows(local_store, local_job["id"]), rows(ray_store, ray_job["id"])
    assert len(a) == 16 and a == b
