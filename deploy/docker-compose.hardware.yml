# mobman on the real robot: the five hardware bridges replace the simulator.
#
#   docker-compose -f docker-compose.yml -f deploy/docker-compose.hardware.yml up
#
# Device settings (defaults in brackets; see docs/hardware.md):
#   MOBMAN_CAN_INTERFACE [socketcan]  MOBMAN_CAN_CHANNEL [can0]  MOBMAN_CAN_BITRATE [500000]
#     for a USB slcan adapter: MOBMAN_CAN_INTERFACE=slcan MOBMAN_CAN_CHANNEL=/dev/ttyACM0
#     and MOBMAN_CAN_DEVICE=/dev/ttyACM0 (mapped into the container)
#   MOBMAN_RMP_TURN_SCALE [deg7.8]   (or rad1024pi: the sources disagree, check on the robot)
#   MOBMAN_LMS_PORT [/dev/ttyUSB0]   MOBMAN_LMS_BAUD [500000]  MOBMAN_LMS_RESOLUTION [1.0]
#   MOBMAN_FRI_BIND [127.0.0.1:49938] set to the address of the NIC the KRC sends to,
#     e.g. 192.168.0.10:49938 (the KRC's FRI config names it)
#   MOBMAN_FRI_RT_PRIORITY [20] SCHED_FIFO priority of the FRI thread (0: off)
#   MOBMAN_CAMERA_SOURCE [0] VideoCapture source: device index, firewire:N, GStreamer pipeline, file
#   MOBMAN_CAMERA_DEVICE [/dev/video0] device node mapped into the container
#   MOBMAN_CAMERA_SIZE [320x240]  MOBMAN_CAMERA_FPS [30]
#   MOBMAN_CAMERA_CALIBRATION [] calibration file (mobman calibrate camera) under deploy/, e.g.
#     /app/deploy/camera.yaml; empty: the simulator's intrinsics
#   MOBMAN_PG70_MODULE [12] SMP module id of the gripper; it shares the RMP's CAN bus
#     (socketcan: both bridges open can0; an slcan adapter cannot be shared by two processes)
#   MOBMAN_PG70_GRIP_CURRENT [2.0] A, current limit of the grasp
#
# segway_rmp, schunk_pg70 and kuka_fri use the host network: socketcan interfaces live in the
# host's network namespace, and FRI must answer within its 1 ms cycle without
# Docker's NAT in the path. They reach the router on its published loopback port.
version: "2.4"

x-bridge: &bridge
  image: mobman:${MOBMAN_TAG:-latest}
  init: true
  stop_grace_period: 5s
  restart: on-failure:5
  depends_on:
    router:
      condition: service_healthy

x-bridge-env: &bridge-env
  MOBMAN_ROBOT: ${MOBMAN_ROBOT:-mm1}
  MOBMAN_TIME_MODE: realtime        # hardware has no lockstep clock
  ZENOH_CONFIG: /app/deploy/zenoh/client.json5
  ZENOH_MODE: client

x-alive-check: &alive-check
  interval: 5s
  timeout: 5s
  retries: 3
  start_period: 60s

services:
  # The simulator is not started on the robot (compose 2.4 cannot delete a service
  # from an override; scale 0 keeps it down).
  sim:
    scale: 0
    restart: "no"

  segway_rmp:
    <<: *bridge
    command: python -m services.segway_rmp
    network_mode: host
    environment:
      <<: *bridge-env
      ZENOH_CONNECT: tcp/127.0.0.1:${MOBMAN_ROUTER_PORT:-7447}
      MOBMAN_INTERFACE: ${MOBMAN_CAN_INTERFACE:-socketcan}
      MOBMAN_CHANNEL: ${MOBMAN_CAN_CHANNEL:-can0}
      MOBMAN_BITRATE: ${MOBMAN_CAN_BITRATE:-500000}
      MOBMAN_TURN_SCALE: ${MOBMAN_RMP_TURN_SCALE:-deg7.8}
    devices:
      - ${MOBMAN_CAN_DEVICE:-/dev/null}:${MOBMAN_CAN_DEVICE:-/dev/null}
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "segway_rmp"]

  sick_lms:
    <<: *bridge
    command: python -m services.sick_lms
    environment:
      <<: *bridge-env
      ZENOH_CONNECT: tcp/router:7447
      MOBMAN_PORT: ${MOBMAN_LMS_PORT:-/dev/ttyUSB0}
      MOBMAN_BAUD: ${MOBMAN_LMS_BAUD:-500000}
      MOBMAN_RESOLUTION: ${MOBMAN_LMS_RESOLUTION:-1.0}
    devices:
      - ${MOBMAN_LMS_PORT:-/dev/ttyUSB0}:${MOBMAN_LMS_PORT:-/dev/ttyUSB0}
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "sick_lms"]

  kuka_fri:
    <<: *bridge
    command: python -m services.kuka_fri
    network_mode: host
    environment:
      <<: *bridge-env
      ZENOH_CONNECT: tcp/127.0.0.1:${MOBMAN_ROUTER_PORT:-7447}
      MOBMAN_BIND: ${MOBMAN_FRI_BIND:-127.0.0.1:49938}
      MOBMAN_RT_PRIORITY: ${MOBMAN_FRI_RT_PRIORITY:-20}   # SCHED_FIFO for the 1 kHz UDP thread
    cap_add:
      - SYS_NICE                    # lets the bridge take SCHED_FIFO; without it, it warns and runs normally
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "kuka_fri"]

  camera:
    <<: *bridge
    command: python -m services.camera
    environment:
      <<: *bridge-env
      ZENOH_CONNECT: tcp/router:7447
      MOBMAN_SOURCE: ${MOBMAN_CAMERA_SOURCE:-0}
      MOBMAN_SIZE: ${MOBMAN_CAMERA_SIZE:-320x240}
      MOBMAN_FPS: ${MOBMAN_CAMERA_FPS:-30}
      MOBMAN_CALIBRATION: ${MOBMAN_CAMERA_CALIBRATION:-}
    devices:
      - ${MOBMAN_CAMERA_DEVICE:-/dev/video0}:${MOBMAN_CAMERA_DEVICE:-/dev/video0}
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "camera"]

  schunk_pg70:
    <<: *bridge
    command: python -m services.schunk_pg70
    network_mode: host
    environment:
      <<: *bridge-env
      ZENOH_CONNECT: tcp/127.0.0.1:${MOBMAN_ROUTER_PORT:-7447}
      MOBMAN_INTERFACE: ${MOBMAN_CAN_INTERFACE:-socketcan}
      MOBMAN_CHANNEL: ${MOBMAN_CAN_CHANNEL:-can0}
      MOBMAN_BITRATE: ${MOBMAN_CAN_BITRATE:-500000}
      MOBMAN_MODULE: ${MOBMAN_PG70_MODULE:-12}
      MOBMAN_GRIP_CURRENT: ${MOBMAN_PG70_GRIP_CURRENT:-2.0}
    healthcheck:
      <<: *alive-check
      test: ["CMD", "python", "/app/deploy/healthcheck.py", "alive", "schunk_pg70"]
