"""The job store's results: finished episodes (every SPEC §8 field, validated first: jobs.records) and the episodes
that raised, written in one transaction per batch; the queries the runner, the reports and the service read them
by (the finished mask, pages of episodes, per-cell sums).  A mixin of ``jobs.store.Store`` over its SQLite file
(jobs.sqlite_file); split from jobs.store (issue 30 item 7)."""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from lanechange.jobs.records import BOOL_KEYS, RECORD_KEYS, RecordError, stored_value, validate_record
from lanechange.jobs.sqlite_file import SQLiteFile


class ResultTable(SQLiteFile):
    """The episodes and errors tables (jobs.schema)."""

    def write_results(
        self,
        job_id: int,
        rows: Sequence[tuple[Any, ...]],
        errors: Sequence[tuple[int, int, int, str, str]] = (),
        *,
        run: int | None = None,
        owner: str | None = None,
    ) -> tuple[int, int]:
        """Store finished episodes (cell, episode, record, elapsed_s[, node]) and errors (cell, episode, seed, error,
        traceback) in one transaction; duplicates are ignored.  Returns (episodes inserted, errors inserted).

        Every record is validated first (RecordError naming the episode and the field; nothing of the batch is
        written), and only a duplicate key is ignored: any other constraint violation raises."""
        for cell, ep, rec, *_ in rows:
            try:
                validate_record(rec)
            except RecordError as exc:
                raise RecordError(f"job {job_id}, cell {cell}, episode {ep}: {exc}") from None
        now = time.time()
        names = ", ".join(RECORD_KEYS)
        marks = ", ".join("?" * (len(RECORD_KEYS) + 7))
        ep_params = [
            (job_id, cell, ep, *(stored_value(rec, k) for k in RECORD_KEYS), elapsed, run, (node or [None])[0], now)
            for cell, ep, rec, elapsed, *node in rows
        ]
        err_params = [(job_id, cell, ep, seed, msg, tb, run, now) for cell, ep, seed, msg, tb in errors]
        with self._write() as conn:
            before = conn.total_changes
            if ep_params:
                conn.executemany(
                    f"INSERT INTO episodes (job_id, cell, episode, {names}, elapsed_s, run, node, created_at) "
                    f"VALUES ({marks}) ON CONFLICT (job_id, cell, episode) DO NOTHING",
                    ep_params,
                )
            n_ep = conn.total_changes - before
            before = conn.total_changes
            if err_params:
                # An episode that was stored cannot also be an error.
                conn.executemany(
                    "INSERT INTO errors (job_id, cell, episode, seed, error, traceback, run, created_at) "
                    "SELECT ?, ?, ?, ?, ?, ?, ?, ? WHERE NOT EXISTS "
                    "(SELECT 1 FROM episodes WHERE job_id = ?1 AND cell = ?2 AND episode = ?3) "
                    "ON CONFLICT (job_id, cell, episode) DO NOTHING",
                    err_params,
                )
            n_err = conn.total_changes - before
            sql = (
                "UPDATE jobs SET episodes_done = episodes_done + ?, episodes_failed = episodes_failed + ?, "
                "updated_at = ?"
            )
            params: list[Any] = [n_ep, n_err, now]
            if owner is not None:
                sql += ", heartbeat = CASE WHEN owner = ? THEN ? ELSE heartbeat END"
                params += [owner, now]
            conn.execute(sql + " WHERE id = ?", [*params, job_id])
        return n_ep, n_err

    def finished_mask(self, job_id: int, n_cells: int, episodes: int) -> np.ndarray:
        """Boolean (n_cells, episodes): episodes already stored or recorded as errors."""
        mask = np.zeros((n_cells, episodes), dtype=bool)
        conn = self._conn()
        for table in ("episodes", "errors"):
            cur = conn.execute(f"SELECT cell, episode FROM {table} WHERE job_id = ?", (job_id,))
            while chunk := cur.fetchmany(10_000):
                idx = np.asarray(chunk, dtype=np.int64).reshape(-1, 2)
                ok = (idx[:, 0] < n_cells) & (idx[:, 1] < episodes)
                mask[idx[ok, 0], idx[ok, 1]] = True
        return mask

    def cells(self, job_id: int) -> list[dict[str, Any]]:
        """The grid of a job: cell index, planner, lam, rho_sim, rho_plan, expansion, terminate_unsafe."""
        rows = self._conn().execute(
            "SELECT cell, planner, lam, rho_sim, rho_plan, expansion, terminate_unsafe FROM cells WHERE job_id = ? "
            "ORDER BY cell",
            (job_id,),
        )
        out = []
        for r in rows:
            d = dict(r)
            d["terminate_unsafe"] = bool(d["terminate_unsafe"])
            out.append(d)
        return out

    def episodes(
        self,
        job_id: int,
        cell: int | None = None,
        *,
        where: dict[str, Any] | None = None,
        sort: str | None = None,
        descending: bool = False,
        offset: int = 0,
        limit: int | None = None,
    ) -> Iterator[dict[str, Any]]:
        """Stored episode records (SPEC §8 fields plus job_id, cell, episode, elapsed_s, run), in key order.

        `where` keeps rows whose record fields equal the given values (e.g. ``{"unsafe": True, "terminal": "lane"}``);
        `sort` orders by one record field (ties in key order); `offset` / `limit` page the result in SQL."""
        clause, params = self._episode_where(job_id, cell, where)
        order = "cell, episode"
        if sort is not None:
            if sort not in (*RECORD_KEYS, "cell", "episode", "elapsed_s"):
                raise ValueError(f"sort: unknown episode field {sort!r}")
            order = f"{sort} {'DESC' if descending else 'ASC'}, cell, episode"
        sql = f"SELECT job_id, cell, episode, {', '.join(RECORD_KEYS)}, elapsed_s, run FROM episodes WHERE {clause}"
        sql += f" ORDER BY {order} LIMIT ? OFFSET ?"
        cur = self._conn().execute(sql, [*params, -1 if limit is None else int(limit), int(offset)])
        while chunk := cur.fetchmany(1000):
            for r in chunk:
                d = dict(r)
                for k in BOOL_KEYS:
                    d[k] = bool(d[k])
                yield d

    def count_episodes(self, job_id: int, cell: int | None = None, *, where: dict[str, Any] | None = None) -> int:
        """Number of stored episode rows of a job (of one cell, matching `where` as in :meth:`episodes`)."""
        clause, params = self._episode_where(job_id, cell, where)
        return int(self._conn().execute(f"SELECT COUNT(*) FROM episodes WHERE {clause}", params).fetchone()[0])

    @staticmethod
    def _episode_where(job_id: int, cell: int | None, where: dict[str, Any] | None) -> tuple[str, list[Any]]:
        """The WHERE clause and parameters of an episode query (field names checked against the record)."""
        parts, params = ["job_id = ?"], [job_id]
        if cell is not None:
            parts.append("cell = ?")
            params.append(cell)
        for key, value in (where or {}).items():
            if key not in (*RECORD_KEYS, "episode"):
                raise ValueError(f"{key}: unknown episode field")
            parts.append(f"{key} = ?")
            params.append(int(value) if key in BOOL_KEYS else value)
        return " AND ".join(parts), params

    def episodes_per_node(self, job_id: int) -> dict[str, int]:
        """Stored episodes of a job by the node that ran them (Ray node id or host name; "" when not recorded)."""
        rows = self._conn().execute(
            "SELECT COALESCE(node, ''), COUNT(*) FROM episodes WHERE job_id = ? GROUP BY node", (job_id,)
        )
        return {str(node): int(n) for node, n in rows}

    def count_errors(self, job_id: int) -> int:
        """Number of stored error rows of a job."""
        return int(self._conn().execute("SELECT COUNT(*) FROM errors WHERE job_id = ?", (job_id,)).fetchone()[0])

    def errors(self, job_id: int, limit: int | None = None) -> list[dict[str, Any]]:
        """Episodes that raised: cell, episode, seed, error, traceback."""
        sql = "SELECT cell, episode, seed, error, traceback, run FROM errors WHERE job_id = ? ORDER BY cell, episode"
        params: list[Any] = [job_id]
        if limit is not None:
            sql += " LIMIT ?"
            params.append(limit)
        return [dict(r) for r in self._conn().execute(sql, params)]

    def cell_rates(self, job_id: int) -> dict[int, np.ndarray]:
        """Per cell of a job, its episodes' hard brakes per km, 1000 * hard_brakes / distance (0 for an episode with
        distance <= 0, as in cell_sums), in episode order: what the bootstrap and the histograms resample ({} for a
        job without episodes)."""
        cur = self._conn().execute(
            "SELECT cell, CASE WHEN distance > 0 THEN 1000.0 * hard_brakes / distance ELSE 0 END FROM episodes "
            "WHERE job_id = ? ORDER BY cell, episode",
            (job_id,),
        )
        rows = np.asarray(cur.fetchall(), dtype=np.float64).reshape(-1, 2)
        if rows.size == 0:
            return {}
        cells, starts = np.unique(rows[:, 0].astype(np.int64), return_index=True)
        return {int(c): part for c, part in zip(cells, np.split(rows[:, 1], starts[1:]), strict=True)}

    def cell_sums(self, job_id: int) -> list[dict[str, Any]]:
        """Per-cell sums that the aggregates are computed from (one SQL pass; memory does not grow with rows).

        ``hbr`` / ``hbr2`` are the sums of the episodes' rates 1000 * hard_brakes / distance and of their squares
        (0 for an episode with distance <= 0): the paper's per-episode-mean hard brakes per km."""
        rows = self._conn().execute(
            """
            SELECT c.cell, c.planner, c.lam, c.rho_sim, c.rho_plan, c.expansion, c.terminate_unsafe,
                   COUNT(e.episode) AS n,
                   COALESCE(SUM(e.success), 0) AS success,
                   COALESCE(SUM(e.unsafe), 0) AS unsafe,
                   COALESCE(SUM(e.success * (1 - e.unsafe)), 0) AS safe_success,
                   COALESCE(SUM(e.hard_brakes), 0) AS hb,
                   COALESCE(SUM(e.hard_brakes * e.hard_brakes), 0) AS hb2,
                   COALESCE(SUM(e.distance / 1000.0), 0) AS km,
                   COALESCE(SUM((e.distance / 1000.0) * (e.distance / 1000.0)), 0) AS km2,
                   COALESCE(SUM(e.hard_brakes * e.distance / 1000.0), 0) AS hb_km,
                   COALESCE(SUM(CASE WHEN e.distance > 0 THEN 1000.0 * e.hard_brakes / e.distance ELSE 0 END), 0)
                       AS hbr,
                   COALESCE(SUM(CASE WHEN e.distance > 0
                                     THEN (1000.0 * e.hard_brakes / e.distance) * (1000.0 * e.hard_brakes / e.distance)
                                     ELSE 0 END), 0) AS hbr2,
                   COALESCE(SUM(e.steps), 0) AS steps,
                   COALESCE(SUM(e.mean_plan_ms * e.steps), 0) AS plan_ms_total,
                   MAX(e.max_plan_ms) AS max_plan_ms,
                   (SELECT COUNT(*) FROM errors x WHERE x.job_id = c.job_id AND x.cell = c.cell) AS errors
            FROM cells c LEFT JOIN episodes e ON e.job_id = c.job_id AND e.cell = c.cell
            WHERE c.job_id = ?
            GROUP BY c.cell ORDER BY c.cell
            """,
            (job_id,),
        )
        out = []
        for r in rows:
            d = dict(r)
            d["terminate_unsafe"] = bool(d["terminate_unsafe"])
            out.append(d)
        return out
