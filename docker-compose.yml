# The controller and the plant emulator as two containers on one CAN bus (docs/deployment.md).
# Every service uses the host's network namespace, where SocketCAN interfaces live.
#
#   sudo modprobe vcan                 # once per boot, on the host (the vcan service creates vcan0)
#   docker compose build               # compose v2; with v1 write docker-compose, same arguments
#   docker compose up --exit-code-from controller controller emulator
#   docker compose run --rm report     # metrics.json, printed; exit as etwrv run's (0 balanced,
#                                      # 3 fell/fault/controller non-zero; docs/processes.md)
#   docker compose ps -a               # exit status of every service
#
# Results (shared volume, ./runs/compose by default): controller_stats.json, controller_trace.csv,
# emulator.json, emulator_trace.csv, bus.log (with --profile logger), metrics.json (report).
# Name the attached services as above: with --exit-code-from, compose stops everything when any
# *attached* container exits, and the one-shot vcan/prepare services exit first by design.
#
# Settings (environment or .env): CAN_INTERFACE / CAN_CHANNEL (python-can's own variables;
# default socketcan vcan0; CAN_CONFIG for extra JSON bus arguments, e.g. udp_multicast's port),
# ETWRV_SCENARIO (fig3), ETWRV_CONTROLLER (fwnn), ETWRV_MODE (emulator: realtime|lockstep) with
# ETWRV_TRIGGER (controller: timer|sync; lockstep needs sync), ETWRV_SENSOR_TIMEOUT_CYCLES (3;
# a shared host without RT priority may need more in realtime), ETWRV_OUT (./runs/compose),
# ETWRV_IMAGE (etwrv:local), BASE_IMAGE (build argument, default python:3.11-slim).

x-etwrv: &etwrv
  image: ${ETWRV_IMAGE:-etwrv:local}
  build:
    context: .
    args:
      BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
  network_mode: host
  environment: &bus-env
    - CAN_INTERFACE=${CAN_INTERFACE:-socketcan}
    - CAN_CHANNEL=${CAN_CHANNEL:-vcan0}
    - CAN_CONFIG
  volumes:
    - ${ETWRV_OUT:-./runs/compose}:/runs

# Healthcheck: a frame matching id/mask arrives on the bus within 2 s (python-can config from env).
x-bus-probe: &bus-probe >-
  import can, sys;
  bus = can.Bus(can_filters=[{"can_id": int(sys.argv[1], 0), "can_mask": int(sys.argv[2], 0)}]);
  msg = bus.recv(2.0); bus.shutdown(); sys.exit(0 if msg is not None else 1)

services:
  vcan:
    # One-shot: create and raise the virtual CAN interface in the host's namespace. Harmless
    # (exit 0) when the bus is not SocketCAN or the channel is not a vcan.
    image: ${ETWRV_IMAGE:-etwrv:local}
    network_mode: host
    cap_add: [NET_ADMIN]
    user: root
    environment: *bus-env
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        set -u
        if [ "$${CAN_INTERFACE}" != socketcan ]; then
          echo "vcan: bus is $${CAN_INTERFACE}, no SocketCAN interface to set up"; exit 0
        fi
        case "$${CAN_CHANNEL}" in
          vcan*) ;;
          *) echo "vcan: $${CAN_CHANNEL} is not a vcan; bring it up on the host (docs/deployment.md)"; exit 0 ;;
        esac
        if ! ip link show "$${CAN_CHANNEL}" >/dev/null 2>&1; then
          if ! ip link add dev "$${CAN_CHANNEL}" type vcan; then
            echo "vcan: cannot create $${CAN_CHANNEL}: the host kernel has no vcan module loaded."
            echo "vcan: on the host run: sudo modprobe vcan"
            echo "vcan: (at every boot: echo vcan | sudo tee /etc/modules-load.d/vcan.conf)"
            exit 1
          fi
        fi
        ip link set up "$${CAN_CHANNEL}"
        ip -brief link show "$${CAN_CHANNEL}"

  prepare:
    # One-shot: the scenario document and controller configuration for this run; removes the
    # results of an earlier run from the folder.
    <<: *etwrv
    command: ["etwrv-compose-run", "prepare", "--scenario", "${ETWRV_SCENARIO:-fig3}",
              "--controller", "${ETWRV_CONTROLLER:-fwnn}", "--out", "/runs"]

  emulator:
    <<: *etwrv
    command: ["etwrv-emulator", "--scenario", "/runs/scenario.json",
              "--mode", "${ETWRV_MODE:-realtime}", "--out", "/runs"]
    depends_on:
      vcan: {condition: service_completed_successfully}
      prepare: {condition: service_completed_successfully}
    healthcheck:
      # ODrive heartbeat (command 0x01) of any node: the emulated drives are on the bus.
      test: ["CMD", "python", "-c", *bus-probe, "0x001", "0x01F"]
      interval: 5s
      timeout: 10s
      retries: 5
      start_period: 10s

  controller:
    <<: *etwrv
    command: ["etwrv-controller", "--trigger", "${ETWRV_TRIGGER:-timer}",
              "--controller", "${ETWRV_CONTROLLER:-fwnn}",
              "--config", "/runs/controller_config.json", "--exit-on-safe",
              "--sensor-timeout-cycles", "${ETWRV_SENSOR_TIMEOUT_CYCLES:-3}",
              "--stats-out", "/runs/controller_stats.json",
              "--trace-out", "/runs/controller_trace.csv"]
    # Real-time set-up (SCHED_FIFO, mlockall): root in the container with these capabilities
    # needs no rtprio/memlock ulimits; the controller prints what it could not get.
    cap_add: [SYS_NICE, IPC_LOCK]
    stop_grace_period: 10s
    depends_on:
      vcan: {condition: service_completed_successfully}
      prepare: {condition: service_completed_successfully}
      emulator: {condition: service_healthy}
    healthcheck:
      # CTRL_STATUS (0x300) at its rate: the controller is alive.
      test: ["CMD", "python", "-c", *bus-probe, "0x300", "0x7FF"]
      interval: 5s
      timeout: 10s
      retries: 5
      start_period: 10s

  logger:
    # Records the whole bus to /runs/bus.log (candump format): docker compose --profile logger up
    <<: *etwrv
    profiles: [logger]
    command: ["python", "-m", "can.logger", "-f", "/runs/bus.log"]
    stop_signal: SIGINT     # can.logger flushes and closes the log on KeyboardInterrupt
    depends_on:
      vcan: {condition: service_completed_successfully}
      prepare: {condition: service_completed_successfully}

  report:
    # metrics.json of the finished run in the shared folder: docker compose run --rm report
    <<: *etwrv
    profiles: [report]
    command: ["etwrv-compose-run", "report", "--out", "/runs", "--mode", "${ETWRV_MODE:-realtime}",
              "--controller", "${ETWRV_CONTROLLER:-fwnn}"]
