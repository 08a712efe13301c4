# mobman: the whole system, one container per service, in real time.
#
#   docker compose up               # with a registry: builds mobman:latest on python:3.11-slim-bookworm
#   deploy/build-images.sh          # offline instead, once: base image, wheelhouse, deps image, this image
#   docker-compose up               # (v1 tool) the same; outputs land in ./runs/$MOBMAN_RUN
#
# Every service is a Zenoh client of the router (no multicast between
# containers). Environment knobs (defaults in brackets):
#   MOBMAN_ROBOT [mm1]  MOBMAN_SCENARIO [shared/scenarios/paper.toml, inside the
#   image; put your own in ./runs and use /runs/FILE.toml]  MOBMAN_RUN [latest]
#   MOBMAN_TIME_MODE [realtime]  MOBMAN_ROUTER_PORT [7447, on 127.0.0.1]
#   MOBMAN_TAG [latest]  MOBMAN_UID/MOBMAN_GID [0] owner of the run outputs
# See docs/docker.md.
version: "2.4"

x-mobman: &mobman
  image: mobman:${MOBMAN_TAG:-latest}   # one image for all; only the router builds it
  init: true                      # tini as PID 1: signals reach python, zombies are reaped
  stop_grace_period: 5s
  restart: on-failure:5           # a crashed service comes back; a clean exit stays down
  environment: &env
    MOBMAN_ROBOT: ${MOBMAN_ROBOT:-mm1}
    MOBMAN_SCENARIO: ${MOBMAN_SCENARIO:-shared/scenarios/paper.toml}
    MOBMAN_TIME_MODE: ${MOBMAN_TIME_MODE:-realtime}
    ZENOH_CONFIG: /app/deploy/zenoh/client.json5
    ZENOH_MODE: client
    ZENOH_CONNECT: tcp/router:7447
  volumes:
    - ./runs:/runs:ro             # custom scenario files (MOBMAN_SCENARIO=/runs/x.toml)
  depends_on:
    router:
      condition: service_healthy

x-alive-check: &alive-check
  interval: 5s
  timeout: 5s
  retries: 3
  start_period: 120s              # importing numpy/cvxpy/OpenCV on a busy 2-core host

services:
  router:
    <<: *mobman
    build:                        # `docker-compose build` builds the shared image once
      context: .
      dockerfile: deploy/Dockerfile
      args:                       # the official Python image (from a registry); offline: deploy/build-images.sh
        BASE_IMAGE: ${MOBMAN_BASE_IMAGE:-python:3.11-slim-bookworm}
    command: >-
      mobman router --zenoh-config deploy/zenoh/router.json5 --listen tcp/0.0.0.0:7447
    restart: on-failure
    depends_on: []
    environment:                  # not the clients' ZENOH_*: the router must not connect to itself
      MOBMAN_ROBOT: ${MOBMAN_ROBOT:-mm1}
    ports:
      - "127.0.0.1:${MOBMAN_ROUTER_PORT:-7447}:7447"   # host tools: mobman monitor, tests
    healthcheck:
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "tcp", "127.0.0.1:7447"]
      interval: 2s
      timeout: 3s
      retries: 5
      start_period: 30s

  localization:
    <<: *mobman
    command: python -m services.localization
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "localization"]

  perception:
    <<: *mobman
    command: python -m services.perception
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "perception"]

  platform_control:
    <<: *mobman
    command: python -m services.platform_control
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "platform_control"]

  arm_control:
    <<: *mobman
    command: python -m services.arm_control
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "arm_control"]

  coordinator:
    <<: *mobman
    command: python -m services.coordinator
    # a restarted coordinator would start the mission over
    restart: "no"
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "coordinator"]

  evaluator:
    <<: *mobman
    # Listens to the run and writes its outputs; exits 0 (success) or 1 (failed
    # mission) once the mission is done: `docker-compose up --exit-code-from evaluator`.
    command: python -m shared.cli evaluate --out /runs/${MOBMAN_RUN:-latest} --exit-when-done
    restart: "no"
    user: "${MOBMAN_UID:-0}:${MOBMAN_GID:-0}"
    volumes:
      - ./runs:/runs              # metrics.json, timeline.csv, weights.png, trajectory.png
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "evaluate"]

  sim:
    <<: *mobman
    # Tick 0 waits until every service's liveliness token is seen (bounded),
    # so the mission clock starts when the whole chain is up.
    command: >-
      python -m sim
      --wait-for localization,perception,platform_control,arm_control,coordinator,evaluate
      --start-timeout 180
    # a restarted simulator would be a different world: the run is void instead
    restart: "no"
    # The world must keep real time even when the host is busy: twice the CPU
    # weight of the other containers (cgroup cpu.shares) when they compete.
    cpu_shares: 2048
    depends_on:
      router:
        condition: service_healthy
      localization:
        condition: service_started
      perception:
        condition: service_started
      platform_control:
        condition: service_started
      arm_control:
        condition: service_started
      coordinator:
        condition: service_started
      evaluator:
        condition: service_started
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "sim"]

  # The live Foxglove view (mobman view), off by default:
  #   docker-compose --profile viewer up     (docker-compose >= 1.28, or `docker compose`)
  # then open ws://127.0.0.1:${MOBMAN_VIEWER_PORT:-8765} in Foxglove (layout: docs/foxglove-layout.json).
  # It binds 0.0.0.0 inside its container; the host publishes it on 127.0.0.1 only.
  viewer:
    <<: *mobman
    profiles: ["viewer"]
    command: mobman view --host 0.0.0.0 --port 8765 --connect tcp/router:7447
    ports:
      - "127.0.0.1:${MOBMAN_VIEWER_PORT:-8765}:8765"
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "tcp", "127.0.0.1:8765"]

  # The whole mission under TLS + access control with throw-away certificates, off by default:
  #   docker-compose --profile secure run --rm secure        (or `docker compose --profile secure run ...`)
  # One container running `mobman run --secure` (docs/docker.md): its router listens on tls/ only,
  # inside the container, every process with its own certificate; outputs in ./runs/${MOBMAN_RUN:-latest}-secure.
  # The per-container TLS stack is the override deploy/zenoh/tls-acl/docker-compose.tls.yml.
  secure:
    <<: *mobman
    profiles: ["secure"]
    command: >-
      mobman run --secure --quiet --scenario ${MOBMAN_SCENARIO:-shared/scenarios/paper.toml}
      --out /runs/${MOBMAN_RUN:-latest}-secure
    restart: "no"
    user: "${MOBMAN_UID:-0}:${MOBMAN_GID:-0}"
    depends_on: []
    environment:                  # none of the stack's ZENOH_*: the run makes its own configuration
      MOBMAN_ROBOT: ${MOBMAN_ROBOT:-mm1}
      HOME: /tmp
    volumes:
      - ./runs:/runs
