# The zfleet image: the `zfleet` console script (world, agent, run, sim, compose,
# health) and its bundled scenarios. Build from the repository root:
#
#   docker build -f deploy/Dockerfile -t zfleet:latest .
#   docker run --rm zfleet:latest sim circle --out /runs/circle
#
# Compose files run it as `zfleet world ...` / `zfleet agent ...` next to the
# official eclipse/zenoh router image (deploy/docker-compose.yml, docs/deploy.md).

# Build stage: the wheel, with protocol._fast compiled (decide()'s searches; without a
# compiler the install falls back to the pure-Python reference, 3-4x slower in a crowd
# with a class-B). The compiler stays in this stage.
FROM python:3.11-slim AS build
RUN apt-get update \
    && apt-get install -y --no-install-recommends gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*
COPY pyproject.toml setup.py README.md /src/
COPY protocol /src/protocol
COPY agent /src/agent
COPY world /src/world
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels /src \
    && python -m zipfile -l /wheels/zfleet-*.whl | grep 'protocol/_fast\..*\.so' > /dev/null

FROM python:3.11-slim

# No .pyc files written at run time, unbuffered logs for `docker logs`, and no
# pip cache or version check in the layers.
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg

# The wheel built above (only what the package is built from: not tests, runs/ or a
# .venv, so the context stays small); every dependency ships manylinux wheels.
COPY --from=build /wheels /wheels
RUN pip install /wheels/zfleet-*.whl && rm -rf /wheels \
    && python -c "import protocol.decision as d; assert d.kernel() == 'c'"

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
