# zfleet on one docker host, written by hand as an example: the bundled `circle`
# scenario (8 class-A agents swapping places across a circle of radius 5 m).
# `zfleet compose SCENARIO --out DIR` writes the same layout for any scenario.
#
#   docker compose -f deploy/docker-compose.yml up --build
#   docker compose -f deploy/docker-compose.yml cp world:/runs ./runs
#
# Every process is a Zenoh client of one router (tcp/router:7447) with an
# explicit endpoint; multicast scouting is off everywhere (docs/deploy.md).

name: zfleet-circle

# The scenario every zfleet process reads (mounted read-only below) and its
# fleet name, for `zfleet health`. Agents take the scenario from here.
x-zfleet-env: &zfleet-env
  ZFLEET_SCENARIO: /scenarios/circle.toml
  ZFLEET_FLEET: zfleet

# Health check timing shared by the world and the agents: each probe is a short
# Zenoh session (~0.3 s of CPU), so not too often.
x-probe: &probe
  interval: 30s
  timeout: 10s
  retries: 3
  start_period: 30s

# Shared by the world and every agent: the project image; docker-init as PID 1
# reaps children and forwards SIGTERM (docker stop), which our processes handle
# by undeclaring and writing their outputs.
x-zfleet-service: &zfleet-service
  image: zfleet:latest
  init: true
  stop_grace_period: 15s
  # Thin-stream TCP: no doubling of the retransmission timeout for a lost
  # segment of a small periodic stream (docs/deploy.md, "Lossy links").
  sysctls: &thin-tcp
    net.ipv4.tcp_thin_linear_timeouts: 1
  depends_on:
    router:
      condition: service_healthy

x-agent: &agent
  <<: *zfleet-service
  # Built by the world service's `build:`, never pulled.
  pull_policy: never
  # The scenario comes from $ZFLEET_SCENARIO, the id from $AGENT_ID.
  command: ["agent", "-c", "/etc/zenoh/agent.json5", "--world-timeout", "120"]
  # A crashed agent, or one that found no world within --world-timeout (exit 1),
  # is started again; one that ends with the run (exit 0) is not.
  restart: on-failure:10
  volumes: ["../protocol/scenarios/circle.toml:/scenarios/circle.toml:ro",
            "./zenoh/agent.json5:/etc/zenoh/agent.json5:ro"]
  depends_on:
    router:
      condition: service_healthy
    world:
      condition: service_started
  # Healthy = its liveliness token (zfleet/@v1/alive/$AGENT_ID) is visible
  # through the router.
  healthcheck:
    <<: *probe
    test: ["CMD", "zfleet", "health", "-c", "/etc/zenoh/agent.json5"]

services:
  router:
    # The official router image, on the same 1.10 line as the eclipse-zenoh
    # Python package the processes use.
    image: eclipse/zenoh:1.10.2
    init: true
    restart: unless-stopped
    sysctls: *thin-tcp
    # REST bound to the container's loopback: only the health check uses it
    # (REST can also publish, so it is not offered to the network).
    command: ["-c", "/etc/zenoh/router.json5", "--rest-http-port", "127.0.0.1:8000"]
    environment:
      RUST_LOG: "${RUST_LOG:-info}"
    volumes: ["./zenoh/router.json5:/etc/zenoh/router.json5:ro"]
    # Host tools reach the router here; loopback only. Other sites' routers
    # need it on a routable address, with TLS (docs/deploy.md, docs/secure.md).
    ports: ["127.0.0.1:${ZENOH_PORT:-7447}:7447"]
    # Healthy = its REST API answers an admin-space query (busybox wget).
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8000/@/*/router"]
      interval: 3s
      timeout: 3s
      retries: 20
      start_period: 5s

  world:
    <<: *zfleet-service
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    # -e names the router again: without -l/-e the world adds a default
    # listener of its own.
    command: ["world", "/scenarios/circle.toml", "-c", "/etc/zenoh/world.json5",
              "-e", "tcp/router:7447", "--out", "/runs/circle", "--start-timeout", "120"]
    # A failed start (not every agent showed up in time) is retried; a finished
    # run (exit 0) is not started again.
    restart: on-failure:3
    environment:
      <<: *zfleet-env
    volumes: ["../protocol/scenarios/circle.toml:/scenarios/circle.toml:ro",
              "./zenoh/world.json5:/etc/zenoh/world.json5:ro", "runs:/runs"]
    # Healthy = its liveliness token (zfleet/@v1/world/alive) is visible.
    healthcheck:
      <<: *probe
      test: ["CMD", "zfleet", "health", "--world", "-c", "/etc/zenoh/world.json5"]

  # One service per class-A agent of circle.toml: compose has no replica index
  # to derive an id from (docker/compose#9153), so each names its own.
  agent-a01:
    <<: *agent
    environment:
      <<: *zfleet-env
      AGENT_ID: a01
  agent-a02:
    <<: *agent
    environment:
      <<: *zfleet-env
      AGENT_ID: a02
  agent-a03:
    <<: *agent
    environment:
      <<: *zfleet-env
      AGENT_ID: a03
  agent-a04:
    <<: *agent
    environment:
      <<: *zfleet-env
      AGENT_ID: a04
  agent-a05:
    <<: *agent
    environment:
      <<: *zfleet-env
      AGENT_ID: a05
  agent-a06:
    <<: *agent
    environment:
      <<: *zfleet-env
      AGENT_ID: a06
  agent-a07:
    <<: *agent
    environment:
      <<: *zfleet-env
      AGENT_ID: a07
  agent-a08:
    <<: *agent
    environment:
      <<: *zfleet-env
      AGENT_ID: a08

# The world's outputs (summary.json, plots, trajectories) live here; copy them
# out with `docker compose cp world:/runs ./runs`.
volumes:
  runs: {}
