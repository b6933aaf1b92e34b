# lanechange HTTP service: `docker build -t lanechange .` then
#   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 -e LANECHANGE_API_KEY=change-me \
#       -v lanechange-data:/app/data lanechange
# Set-up is the tested Makefile path (`make install`: a venv in .venv and `pip install -e '.[dev]'`), so the
# image runs exactly what `make serve` runs on a fresh machine.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_NUM_THREADS=1

RUN apt-get update \
    && apt-get install -y --no-install-recommends make \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 1000 --shell /usr/sbin/nologin lanechange \
    && mkdir -p /app \
    && chown lanechange:lanechange /app

WORKDIR /app
USER lanechange

# Dependencies first (cached while only the sources change), then the sources.
COPY --chown=lanechange:lanechange pyproject.toml README.md Makefile ./
COPY --chown=lanechange:lanechange core ./core
COPY --chown=lanechange:lanechange jobs ./jobs
COPY --chown=lanechange:lanechange server ./server
COPY --chown=lanechange:lanechange cli ./cli
COPY --chown=lanechange:lanechange bench ./bench
COPY --chown=lanechange:lanechange static ./static
RUN make install PY=python3 && mkdir -p /app/data

# Warm the numba cache (.numba-cache/, keyed by core's source hash) so the first request does not compile:
# the simulator kernels, then one short episode of each search planner (MDP, QMDP, POMCPOW, aggressiveness filter).
RUN .venv/bin/lanechange simulate --policy heuristic --rho 0 --episodes 1 --seed 0 --json \
    && for planner in omniscient qmdp pomcpow; do \
         .venv/bin/lanechange episode --planner "$planner" --rho 0.75 --iterations 20 --depth 5 --json > /dev/null; \
       done \
    && .venv/bin/lanechange episode --planner mean-state-mdp --rho 1 --iterations 20 --depth 5 --json > /dev/null \
    && .venv/bin/lanechange episode --planner pomcpow --rho 1 --iterations 20 --depth 5 --json > /dev/null

# In a container the service must listen on every interface for -p to reach it; publish the ports on
# 127.0.0.1 (as above) or set LANECHANGE_API_KEY before exposing them further.
ENV LANECHANGE_HOST=0.0.0.0 \
    LANECHANGE_PORT=8000 \
    LANECHANGE_VISER_PORT=8080 \
    LANECHANGE_DB=/app/data/jobs.sqlite
VOLUME ["/app/data"]
EXPOSE 8000 8080

HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD [".venv/bin/python", "-c", "import os, sys, urllib.request; port = os.environ.get('LANECHANGE_PORT', '8000'); r = urllib.request.urlopen(f'http://127.0.0.1:{port}/health', timeout=4); sys.exit(r.status != 200)"]

# What `make serve` runs (without make in between, so `docker stop`'s SIGTERM reaches uvicorn: graceful shutdown
# re-queues a running job, which resumes on the next start).
CMD [".venv/bin/lanechange", "serve"]
