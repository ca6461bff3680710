# The controller on real ODrive drives (CAN Simple, firmware 0.5.6): no emulator.
# Bring-up checklist first: docs/deployment.md ("Real drives"). Bus: can0 at 1 Mbit/s, set on
# the host (a container must not reconfigure the host's CAN controller):
#
#   sudo ip link set can0 down
#   sudo ip link set can0 type can bitrate 1000000 restart-ms 100
#   sudo ip link set can0 txqueuelen 1000 up
#   docker compose -f docker-compose.drives.yml up --exit-code-from controller controller
#   docker compose -f docker-compose.drives.yml --profile logger up    # controller + bus log
#   (compose v1: docker-compose instead of docker compose, the same arguments)
#
# The can0-check service refuses to start the controller unless can0 exists, is a CAN interface,
# is up, in ERROR-ACTIVE state and at CAN_BITRATE (default 1000000; the ODrive's
# config.can.baud_rate must match). Settings: CAN_CHANNEL (can0), CAN_BITRATE, ETWRV_CONFIG
# (controller configuration with the vehicle's real geometry and limits, default
# ./config/controller.json), ETWRV_LEFT_NODE / ETWRV_RIGHT_NODE (0 / 1),
# ETWRV_LEFT_DIRECTION / ETWRV_RIGHT_DIRECTION (1 / -1 per axis: motor-positive to
# wheel-forward), ETWRV_OUT (./runs/drives), ETWRV_IMAGE (etwrv:local).

x-etwrv: &etwrv
  image: ${ETWRV_IMAGE:-etwrv:local}
  build:
    context: .
    args:
      BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}
  network_mode: host
  environment: &bus-env
    - CAN_INTERFACE=socketcan
    - CAN_CHANNEL=${CAN_CHANNEL:-can0}
    - CAN_BITRATE=${CAN_BITRATE:-1000000}
  volumes:
    - ${ETWRV_OUT:-./runs/drives}:/runs

services:
  can0-check:
    # One-shot, read-only: checks the interface the host brought up; prints the commands if not.
    image: ${ETWRV_IMAGE:-etwrv:local}
    network_mode: host
    environment: *bus-env
    entrypoint: ["/bin/sh", "-c"]
    command:
      - |
        set -u
        dev=$${CAN_CHANNEL}; want=$${CAN_BITRATE}
        hint() {
          echo "can0-check: on the host run:"
          echo "  sudo ip link set $$dev down"
          echo "  sudo ip link set $$dev type can bitrate $$want restart-ms 100"
          echo "  sudo ip link set $$dev txqueuelen 1000 up"
          exit 1
        }
        info=$$(ip -details link show "$$dev" 2>/dev/null) || { echo "can0-check: no interface $$dev (adapter plugged in? driver loaded?)"; hint; }
        echo "$$info"
        echo "$$info" | grep -q "link/can" || { echo "can0-check: $$dev is not a CAN interface"; hint; }
        echo "$$info" | grep -q "state UP\|,UP" || { echo "can0-check: $$dev is down"; hint; }
        echo "$$info" | grep -q "bitrate $$want " || { echo "can0-check: $$dev is not at $$want bit/s"; hint; }
        if echo "$$info" | grep -q "can state BUS-OFF\|can state ERROR-PASSIVE"; then
          echo "can0-check: $$dev is not ERROR-ACTIVE (termination? bitrate of the drives?)"; hint
        fi
        echo "can0-check: $$dev up at $$want bit/s"

  controller:
    <<: *etwrv
    command: ["etwrv-controller", "--trigger", "timer", "--controller", "${ETWRV_CONTROLLER:-fwnn}",
              "--config", "/config/controller.json",
              "--left-node", "${ETWRV_LEFT_NODE:-0}", "--right-node", "${ETWRV_RIGHT_NODE:-1}",
              "--left-direction", "${ETWRV_LEFT_DIRECTION:-1}",
              "--right-direction", "${ETWRV_RIGHT_DIRECTION:-1}",
              "--exit-on-safe",
              "--stats-out", "/runs/controller_stats.json",
              "--trace-out", "/runs/controller_trace.csv"]
    volumes:
      - ${ETWRV_OUT:-./runs/drives}:/runs
      - ${ETWRV_CONFIG:-./config/controller.json}:/config/controller.json:ro
    # Real-time set-up (SCHED_FIFO, mlockall): root in the container with these capabilities
    # needs no rtprio/memlock ulimits; the controller prints what it could not get.
    cap_add: [SYS_NICE, IPC_LOCK]
    stop_grace_period: 10s     # SIGTERM: torque 0, both axes IDLE, stats written
    depends_on:
      can0-check: {condition: service_completed_successfully}
    healthcheck:
      test: ["CMD", "python", "-c",
             "import can, sys; bus = can.Bus(can_filters=[{'can_id': 0x300, 'can_mask': 0x7FF}]); msg = bus.recv(2.0); bus.shutdown(); sys.exit(0 if msg is not None else 1)"]
      interval: 5s
      timeout: 10s
      retries: 5
      start_period: 15s

  logger:
    <<: *etwrv
    profiles: [logger]
    command: ["python", "-m", "can.logger", "-f", "/runs/bus.log"]
    stop_signal: SIGINT
    depends_on:
      can0-check: {condition: service_completed_successfully}
