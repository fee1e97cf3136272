# The zfleet image: the `zfleet` console script (world, agent, run, sim, compose,
# health) and its bundled scenarios. Build from the repository root:
#
#   docker build -f deploy/Dockerfile -t zfleet:latest .
#   docker run --rm zfleet:latest sim circle --out /runs/circle
#
# Compose files run it as `zfleet world ...` / `zfleet agent ...` next to the
# official eclipse/zenoh router image (deploy/docker-compose.yml, docs/deploy.md).
FROM python:3.11-slim

# No .pyc files written at run time, unbuffered logs for `docker logs`, and no
# pip cache or version check in the layers.
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg

# Only what the package is built from (not tests, runs/ or a .venv), so the
# context stays small and code changes do not invalidate more than this layer.
# Every dependency ships manylinux wheels: no compiler in the image.
COPY pyproject.toml README.md /src/
COPY protocol /src/protocol
COPY agent /src/agent
COPY world /src/world
RUN pip install /src && rm -rf /src

# An unprivileged user. /scenarios is where compose mounts scenario files
# (read-only); /runs is owned by the user so a named volume mounted there is
# writable by the world process.
RUN useradd --create-home --uid 10001 --user-group zfleet \
    && mkdir -p /scenarios /runs \
    && chown zfleet:zfleet /runs
USER zfleet
WORKDIR /runs

ENTRYPOINT ["zfleet"]
CMD ["--help"]
