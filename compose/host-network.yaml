# An override of compose.yaml for a Docker host where container traffic must
# stay on loopback (no bridge network, e.g. dockerd --bridge=none
# --iptables=false): every service on the host's network, the router listening
# on 127.0.0.1:${JITTERLOOP_PORT} (default 7447), every client connecting
# there, and the router's health check probing that port.
#
#   docker-compose -f compose.yaml -f compose/host-network.yaml up --build \
#       --abort-on-container-exit --exit-code-from coordinator
#
# (`docker compose` works the same). compose/docker_e2e.py runs it on a free
# port. Everything else (image, commands, secrets, the recordings volume) is
# compose.yaml's.

services:
  router:
    network_mode: host
    environment:
      JITTERLOOP_LISTEN: "tcp/127.0.0.1:${JITTERLOOP_PORT:-7447}"
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', ${JITTERLOOP_PORT:-7447}), 2).close()"]
  sensor:
    network_mode: host
    environment:
      JITTERLOOP_CONNECT: "tcp/127.0.0.1:${JITTERLOOP_PORT:-7447}"
  bus:
    network_mode: host
    environment:
      JITTERLOOP_CONNECT: "tcp/127.0.0.1:${JITTERLOOP_PORT:-7447}"
  controller:
    network_mode: host
    environment:
      JITTERLOOP_CONNECT: "tcp/127.0.0.1:${JITTERLOOP_PORT:-7447}"
  actuator:
    network_mode: host
    environment:
      JITTERLOOP_CONNECT: "tcp/127.0.0.1:${JITTERLOOP_PORT:-7447}"
  plant:
    network_mode: host
    environment:
      JITTERLOOP_CONNECT: "tcp/127.0.0.1:${JITTERLOOP_PORT:-7447}"
  recorder:
    network_mode: host
    environment:
      JITTERLOOP_CONNECT: "tcp/127.0.0.1:${JITTERLOOP_PORT:-7447}"
  coordinator:
    network_mode: host
    environment:
      JITTERLOOP_CONNECT: "tcp/127.0.0.1:${JITTERLOOP_PORT:-7447}"
