# jitterloop on Docker Compose: a Zenoh router and one container per service,
# all from the image of ./Dockerfile, all configured by one file,
# compose/jitterloop.toml (mounted read-only at /config/jitterloop.toml; the
# JITTERLOOP_* environment variables override it, see services/deploy/service_config.py).
#
# Secrets: each container gets only the files it needs, under /run/secrets
# (compose's `secrets`, from compose/secrets/): the SecOC key only the sensor,
# the controller and the actuator (JITTERLOOP_KEY_FILE); each client only its
# own Zenoh login (JITTERLOOP_CREDENTIALS, one user:password line); the router
# the list of every user, to authenticate them. The services run as the
# image's unprivileged user `jitterloop` (uid 10001): the secret files must be
# readable by it (`jitterloop keygen` writes them mode 0600 for you: make them
# readable to uid 10001, e.g. `chmod 0644`, or `chgrp 10001` and `chmod 0640`).
#
# Run the reference experiment (first-order plant, reference delay, models 1
# and 2, seed 0, virtual clock) and exit with the coordinator's status:
#
#   docker compose up --build --abort-on-container-exit --exit-code-from coordinator
#
# The coordinator waits for every node and the recorder, runs the two
# scenarios, waits until the recorder has written each run's MCAP and .rrd,
# tells every service to exit and exits itself; the node services and the
# recorder exit 0 when told; the router routes until compose stops it
# (SIGTERM, sent on the coordinator's exit by --abort-on-container-exit).
# Recordings are on the named volume `recordings` (the recorder's /recordings):
#
#   docker run --rm -v jitterloop_recordings:/recordings alpine ls /recordings
#
# (the volume's name is prefixed with the compose project, the folder name by
# default). Nothing restarts: a service that ends stays ended (restart: "no").
#
# Every service is a Zenoh client of `router` (tcp/router:7447) on compose's
# default bridge network; clients also retry their connection for up to 60 s
# (compose/jitterloop.toml), so the start order is not critical; depends_on
# waits for the router's health check. Where containers may use loopback only
# (no bridge), add the override compose/host-network.yaml (every service on
# the host's network, the router on 127.0.0.1):
#
#   docker compose -f compose.yaml -f compose/host-network.yaml up --build \
#       --abort-on-container-exit --exit-code-from coordinator
#
# compose/docker_e2e.py does all of it on a machine with no registry (a local
# python:3.11-slim, its own dockerd) and checks the recordings.
#
# tests/services/deploy/test_compose.py checks this file statically (and with
# `docker-compose config` where installed) and runs every service's own
# command as a local process, each in its own Linux network namespace where
# the machine allows it; tests/services/deploy/test_compose_docker.py runs it on a
# Docker engine (compose/docker_e2e.py).

services:
  # The Zenoh router (services/deploy/router.py), in the project's own image: no zenohd needed.
  router:
    build: .
    image: jitterloop:local
    command: ["service", "router", "--config", "/config/jitterloop.toml"]
    secrets:
      - zenoh_users
    environment:
      # where the router listens: the port every client's connect names
      JITTERLOOP_LISTEN: "tcp/0.0.0.0:7447"
      # every user:password line: the router authenticates them all
      JITTERLOOP_CREDENTIALS: /run/secrets/zenoh_users
    volumes:
      - ./compose/jitterloop.toml:/config/jitterloop.toml:ro
    healthcheck:
      # healthy once the router accepts TCP connections on its port
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 7447), 2).close()"]
      interval: 2s
      timeout: 3s
      retries: 30
      start_period: 1s
    init: true
    restart: "no"

  # Samples the plant output every h and sends M1 over the bus.
  sensor:
    build: .
    image: jitterloop:local
    command: ["service", "sensor", "--config", "/config/jitterloop.toml"]
    environment:
      JITTERLOOP_CREDENTIALS: /run/secrets/login_sensor
      JITTERLOOP_KEY_FILE: /run/secrets/secoc_key
    secrets:
      - secoc_key
      - login_sensor
    volumes:
      - ./compose/jitterloop.toml:/config/jitterloop.toml:ro
    depends_on:
      router:
        condition: service_healthy
    init: true
    restart: "no"

  # The CAN bus emulation proxy: arbitration, bit times, the injected delay.
  bus:
    build: .
    image: jitterloop:local
    command: ["service", "bus", "--config", "/config/jitterloop.toml"]
    environment:
      JITTERLOOP_CREDENTIALS: /run/secrets/login_bus
    secrets:
      - login_bus
    volumes:
      - ./compose/jitterloop.toml:/config/jitterloop.toml:ro
    depends_on:
      router:
        condition: service_healthy
    init: true
    restart: "no"

  # RLS identification + pole placement; sends M2.
  controller:
    build: .
    image: jitterloop:local
    command: ["service", "controller", "--config", "/config/jitterloop.toml"]
    environment:
      JITTERLOOP_CREDENTIALS: /run/secrets/login_controller
      JITTERLOOP_KEY_FILE: /run/secrets/secoc_key
    secrets:
      - secoc_key
      - login_controller
    volumes:
      - ./compose/jitterloop.toml:/config/jitterloop.toml:ro
    depends_on:
      router:
        condition: service_healthy
    init: true
    restart: "no"

  # Applies u(k) when M2 arrives.
  actuator:
    build: .
    image: jitterloop:local
    command: ["service", "actuator", "--config", "/config/jitterloop.toml"]
    environment:
      JITTERLOOP_CREDENTIALS: /run/secrets/login_actuator
      JITTERLOOP_KEY_FILE: /run/secrets/secoc_key
    secrets:
      - secoc_key
      - login_actuator
    volumes:
      - ./compose/jitterloop.toml:/config/jitterloop.toml:ro
    depends_on:
      router:
        condition: service_healthy
    init: true
    restart: "no"

  # Hosts the continuous-time plant.
  plant:
    build: .
    image: jitterloop:local
    command: ["service", "plant", "--config", "/config/jitterloop.toml"]
    environment:
      JITTERLOOP_CREDENTIALS: /run/secrets/login_plant
    secrets:
      - login_plant
    volumes:
      - ./compose/jitterloop.toml:/config/jitterloop.toml:ro
    depends_on:
      router:
        condition: service_healthy
    init: true
    restart: "no"

  # Writes one MCAP + one Rerun .rrd per run to the recordings volume.
  recorder:
    build: .
    image: jitterloop:local
    command: ["service", "recorder", "--config", "/config/jitterloop.toml"]
    environment:
      JITTERLOOP_CREDENTIALS: /run/secrets/login_recorder
    secrets:
      - login_recorder
    volumes:
      - ./compose/jitterloop.toml:/config/jitterloop.toml:ro
      - recordings:/recordings
    depends_on:
      router:
        condition: service_healthy
    # No init process, as for the coordinator: the recorder exits 0 on the
    # coordinator's exit, after closing its last files, even when compose's
    # abort reaches it first. Killed after stop_grace_period if stuck (a crash
    # loses at most the open MCAP chunk).
    init: false
    stop_grace_period: 30s
    restart: "no"

  # Runs the [run] scenarios of the config, then tells everyone to exit and exits itself.
  coordinator:
    build: .
    image: jitterloop:local
    command: ["service", "coordinator", "--config", "/config/jitterloop.toml"]
    environment:
      JITTERLOOP_CREDENTIALS: /run/secrets/login_coordinator
    secrets:
      - login_coordinator
    volumes:
      - ./compose/jitterloop.toml:/config/jitterloop.toml:ro
    depends_on:
      router:
        condition: service_healthy
    # No init process: as PID 1 the coordinator ignores SIGTERM (Linux does not
    # deliver a signal to a namespace's init unless it handles it), so the stop
    # that --abort-on-container-exit sends when the first service exits (a node
    # leaves as soon as it reads the coordinator's exit, maybe before the
    # coordinator has finished) cannot cut its clean exit short. A hung one is
    # killed after stop_grace_period.
    init: false
    stop_grace_period: 30s
    restart: "no"

volumes:
  # every run's MCAP and .rrd
  recordings: {}

secrets:
  # the SecOC MAC key (M1 and M2): sensor, controller, actuator
  secoc_key:
    file: ./compose/secrets/jitterloop.key
  # every service's Zenoh login: the router only
  zenoh_users:
    file: ./compose/secrets/users.txt
  # one Zenoh login each (its line of users.txt)
  login_sensor:
    file: ./compose/secrets/login-sensor.txt
  login_bus:
    file: ./compose/secrets/login-bus.txt
  login_controller:
    file: ./compose/secrets/login-controller.txt
  login_actuator:
    file: ./compose/secrets/login-actuator.txt
  login_plant:
    file: ./compose/secrets/login-plant.txt
  login_recorder:
    file: ./compose/secrets/login-recorder.txt
  login_coordinator:
    file: ./compose/secrets/login-coordinator.txt
