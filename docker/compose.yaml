# PX4 SITL x3 (SIH quadx, headless) + mosquitto + the ftf-offboard supervisor, host networking.
#   docker compose -f docker/compose.yaml up --build
# Instance i: MAV_SYS_ID i+1, offboard API link to 127.0.0.1:14540+i (as sitl/px4_sitl_3.toml).
# Logs land in docker/runs/. Watch the bus with: mosquitto_sub -t 'ftf/#' -v
# UNTESTED: Docker does not run on the machine this project was built on; the PX4 image and
# entrypoint details come from PX4's Tools/packaging/containers (px4io/px4-sitl, PX4 >= v1.17).
# Host networking needs Linux; on Docker Desktop see docker/README.md.
# ArduPilot instead (profile "ardupilot"): three ArduCopter 4.7 SITL instances built from
# ArduPilot's source (docker/ardupilot-sitl.Dockerfile) and the supervisor flying
# sitl/ardupilot_sitl_3.toml over TCP 5760+10i:
#   docker compose -f docker/compose.yaml --profile ardupilot up --build ardupilot ardupilot_supervisor

x-px4: &px4
  image: px4io/px4-sitl:${PX4_SITL_TAG:-latest}
  network_mode: host
  environment:
    PX4_SIM_MODEL: sihsim_quadx
  restart: "no"

services:
  px4_0:
    <<: *px4
    command: ["-i", "0", "-d"]
  px4_1:
    <<: *px4
    command: ["-i", "1", "-d"]
  px4_2:
    <<: *px4
    command: ["-i", "2", "-d"]

  mosquitto:
    image: eclipse-mosquitto:2
    network_mode: host
    volumes:
      - ./mosquitto:/mosquitto/config:ro    # mosquitto.conf, acl, passwords (you create it)

  supervisor:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    network_mode: host
    depends_on: [px4_0, px4_1, px4_2, mosquitto]
    environment:
      FTF_MQTT_PASSWORD: ${FTF_MQTT_PASSWORD:?export the supervisor's broker password (docker/README.md)}
    volumes:
      - ./runs:/app/runs
    # The supervisor waits for every vehicle's heartbeat and position itself; the sleep gives
    # PX4 time to boot and its estimator time to get a GPS origin first.
    entrypoint: ["sh", "-c", "sleep 15 && exec ftf-offboard fly /app/docker/formation.toml"]

  ardupilot:
    profiles: ["ardupilot"]
    build:
      context: ..
      dockerfile: docker/ardupilot-sitl.Dockerfile
    network_mode: host
    command: ["3", "3"]          # 3 instances, homes 3 m apart along East (TCP 5760, 5770, 5780)

  ardupilot_supervisor:
    profiles: ["ardupilot"]
    build:
      context: ..
      dockerfile: docker/Dockerfile
    network_mode: host
    depends_on: [ardupilot]
    volumes:
      - ./runs:/app/runs
    # The connect phase waits up to 90 s for ArduPilot's EKF (≈ 41 s after the first connection);
    # the sleep only lets the SITL processes open their ports.
    entrypoint: ["sh", "-c", "sleep 5 && exec ftf-offboard fly /app/sitl/ardupilot_sitl_3.toml"]
