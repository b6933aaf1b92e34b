# lanechange HTTP service.  `make docker-check` builds this image with docker or podman and checks it (README
# "Docker").  By hand:
#   docker build -t lanechange .
#   podman build --format docker -t lanechange .   # podman's default OCI format drops the HEALTHCHECK below
#   docker run --rm -p 127.0.0.1:8000:8000 -p 127.0.0.1:8080:8080 -e LANECHANGE_API_KEY=change-me \
#       -v lanechange-data:/app/data lanechange
#
# Base: Python 3.11 on Debian 12 (what the project is tested with), pinned by tag.  Digest: not recorded here, as
# no container registry was reachable where this file was written; `make docker-check` prints the digest of the
# base it built on (`base_digest`), to be written here as `# digest: sha256:...` by whoever builds against the
# registry's image (`docker buildx imagetools inspect python:3.11-slim-bookworm`).
FROM python:3.11-slim-bookworm

# NUMBA_CPU_NAME=generic (for the warm-up below and for the service): numba keys its on-disk cache by the CPU it
# compiles for, so kernels cached for the build host's CPU would be recompiled (~30 s) on any other CPU; the generic
# x86-64 target is valid on every one, at a measured cost in kernel speed (README "Docker").
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_NUM_THREADS=1 \
    NUMBA_CPU_NAME=generic

RUN useradd --create-home --uid 1000 --shell /usr/sbin/nologin lanechange \
    && mkdir -p /app/data \
    && chown -R lanechange:lanechange /app

WORKDIR /app
USER lanechange

# 1. Dependencies: the build backend, the pinned runtime dependencies of pyproject.toml and every optional group
#    except the development ones (`dev`, `docs`): the service, recordings and Ray extras (scripts/
#    image_requirements.py lists them, so an extra added later needs no edit here); no dev tools.  This layer is
#    rebuilt only when pyproject.toml (or that script) changes.
COPY --chown=lanechange:lanechange pyproject.toml ./
COPY --chown=lanechange:lanechange scripts/image_requirements.py ./scripts/
RUN python3 -m venv .venv \
    && .venv/bin/python scripts/image_requirements.py pyproject.toml > /tmp/requirements.txt \
    && .venv/bin/pip install --quiet -r /tmp/requirements.txt \
    && rm /tmp/requirements.txt

# 2. Warm the numba cache (.numba-cache/, keyed by core's source hash) so the service starts warm: every kernel the
#    service, planners, filters and Gymnasium env use (python -m lanechange.server.warmup; issue 18 item 6).  Only
#    what the warm-up needs is copied first (the package root, core/, and server/warmup.py, which imports nothing
#    of the project outside core/: issue 28 item 1), run from the source folders without an install, so an edit
#    outside core/ reuses this layer.  tests/test_server_docker.py imports the warm-up from exactly these files.
COPY --chown=lanechange:lanechange lanechange ./lanechange
COPY --chown=lanechange:lanechange core ./core
COPY --chown=lanechange:lanechange server/__init__.py server/warmup.py ./server/
RUN PYTHONPATH=/app .venv/bin/python -m lanechange.server.warmup

# 3. The other sources, installed without resolving dependencies again (editable, so static/ and the numba cache
#    live in /app, as in a checkout).  An edit outside core/ rebuilds only from here.
COPY --chown=lanechange:lanechange README.md ./
COPY --chown=lanechange:lanechange jobs ./jobs
COPY --chown=lanechange:lanechange server ./server
COPY --chown=lanechange:lanechange cli ./cli
COPY --chown=lanechange:lanechange bench ./bench
COPY --chown=lanechange:lanechange static ./static
RUN .venv/bin/pip install --quiet --no-deps --no-build-isolation -e .

# In a container the service must listen on every interface for -p to reach it; publish the ports on
# 127.0.0.1 (as above) or set LANECHANGE_API_KEY before exposing them further.
ENV LANECHANGE_HOST=0.0.0.0 \
    LANECHANGE_PORT=8000 \
    LANECHANGE_VISER_PORT=8080 \
    LANECHANGE_DB=/app/data/jobs.sqlite
VOLUME ["/app/data"]
EXPOSE 8000 8080

# Healthy once /health answers and the start-up warm-up is over (`warming` false; with the cache warmed above it
# only loads the kernels, a few seconds).  --start-interval: probed every 2 s while starting, not every 30 s.
HEALTHCHECK --interval=30s --timeout=5s --start-period=300s --start-interval=2s --retries=3 \
    CMD [".venv/bin/python", "-c", "import json, os, sys, urllib.request; port = os.environ.get('LANECHANGE_PORT', '8000'); r = urllib.request.urlopen(f'http://127.0.0.1:{port}/health', timeout=4); sys.exit(r.status != 200 or json.load(r)['warming'])"]

# What `make serve` runs (without make in between, so `docker stop`'s SIGTERM reaches uvicorn: graceful shutdown
# re-queues a running job, which resumes on the next start).
CMD [".venv/bin/lanechange", "serve"]
