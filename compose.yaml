# jitterloop on Docker Compose: a Zenoh router and one container per service,
# all from the image of ./Dockerfile, all configured by one file,
# compose/jitterloop.toml (the compose/ folder, with its secrets/, is mounted read-only at /config; the
# JITTERLOOP_* environment variables override it, see services/deploy/service_config.py).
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
# Every service is a Zenoh client of `router` (tcp/router:7447); clients also
# retry their connection for up to 60 s (compose/jitterloop.toml), so the
# start order is not critical; depends_on waits for the router's health check.
#
# No Docker engine is needed to test this file: tests/services/deploy/test_compose.py
# checks it statically (and with `docker-compose config` where installed) and
# runs every service's own command as a local process, each in its own Linux
# network namespace where the machine allows it.

services:
  # The Zenoh router (services/deploy/router.py), in the project's own image: no zenohd needed.
  router:
    build: .
    image: jitterloop:local
    command: ["service", "router", "--config", "/config/jitterloop.toml"]
    environment:
      # where the router listens: the port every client's connect names
      JITTERLOOP_LISTEN: "tcp/0.0.0.0:7447"
    volumes:
      - ./compose:/config:ro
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
    volumes:
      - ./compose:/config:ro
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
    volumes:
      - ./compose:/config:ro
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
    volumes:
      - ./compose:/config:ro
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
    volumes:
      - ./compose:/config:ro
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
    volumes:
      - ./compose:/config:ro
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
    volumes:
      - ./compose:/config:ro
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
    volumes:
      - ./compose:/config:ro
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
