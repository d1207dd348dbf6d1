# The grip fleet: a Zenoh router, the HTTP gateway (on the operators'
# network, which no robot joins), the registry, and per robot an on-board
# router, the MuJoCo plant, ingest, estimator and planner; the last one
# a ROS 2 robot (ros2-robots.json: its plant speaks nav_msgs/Odometry and
# TwistStamped, its ingest and planner those topics); with the
# monitoring profile, a Prometheus with the fleet's alert rules.
# Rendered by `grip deploy render --robots 3` (deploy/fleet up runs it;
# ROBOTS=N deploy/fleet up for another N, ETCD=3 for the registry as two
# instances over a 3-node etcd cluster);
# edit the renderer (services/grip/src/deploy.rs), not this file.
# Each container mounts only its own certificate and key (and the CA's
# certificate, never its key) and runs as an unprivileged user: GRIP_UID,
# GRIP_GID (deploy/fleet sets them to whoever owns the key files).
version: "2.4"

x-grip: &grip
  image: "grip:local"
  user: "${GRIP_UID:-10001}:${GRIP_GID:-10001}"
  dns_opt: ["timeout:1", "attempts:1"]
  environment:
    GRIP_FLEET: "demo"
    RUST_LOG: "info"
    # One malloc arena: each reconnection to a restarted router runs new
    # threads, and glibc gave them arenas of their own that stay resident.
    MALLOC_ARENA_MAX: "1"
  restart: "on-failure"

x-plant: &plant
  image: "grip-plant:local"
  user: "${GRIP_UID:-10001}:${GRIP_GID:-10001}"
  dns_opt: ["timeout:1", "attempts:1"]
  restart: "on-failure"

x-monitoring: &monitoring
  image: "grip-prometheus:local"
  user: "${GRIP_UID:-10001}:${GRIP_GID:-10001}"
  dns_opt: ["timeout:1", "attempts:1"]
  restart: "on-failure"

services:
  router:
    <<: *grip
    hostname: "router"
    command: ["grip-router", "--instance", "router", "--zenoh-config", "/etc/grip/zenoh/router.json5"]
    networks: ["fleet", "operator"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/router.pem:/etc/grip/tls/router.pem:ro"
      - "./tls/router.key:/etc/grip/tls/router.key:ro"
    ports: ["127.0.0.1:7447:7447"]
  gateway:
    <<: *grip
    hostname: "gateway"
    command: ["grip-router", "--gateway-only", "--instance", "gateway", "--rest", "0.0.0.0:8000", "--rest-token-file", "/etc/grip/tls/gateway.token", "--zenoh-config", "/etc/grip/zenoh/gateway.json5"]
    networks: ["operator"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/gateway.pem:/etc/grip/tls/gateway.pem:ro"
      - "./tls/gateway.key:/etc/grip/tls/gateway.key:ro"
      - "./tls/gateway.token:/etc/grip/tls/gateway.token:ro"
    ports: ["127.0.0.1:8000:8000"]
  registry:
    <<: *grip
    hostname: "registry"
    command: ["grip-registry", "--instance", "registry", "--db", "/var/lib/grip/registry.redb", "--model", "0fe8347bb78a597c86382b4694b4a3fb", "--zenoh-config", "/etc/grip/zenoh/registry.json5"]
    networks: ["fleet"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/registry.pem:/etc/grip/tls/registry.pem:ro"
      - "./tls/registry.key:/etc/grip/tls/registry.key:ro"
      - "./data/registry:/var/lib/grip"
  robot-1-router:
    <<: *grip
    hostname: "robot-1-router"
    command: ["grip-router", "--instance", "robot-1", "--watch-uplink", "router", "--zenoh-config", "/etc/grip/zenoh/robot-1-router.json5"]
    networks: ["fleet", "robot-1-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-1.pem:/etc/grip/tls/robot-1.pem:ro"
      - "./tls/robot-1.key:/etc/grip/tls/robot-1.key:ro"
  robot-1-plant:
    <<: *plant
    hostname: "robot-1-plant"
    command: ["python3", "-m", "grip_sim", "run", "--scenario", "/etc/grip/scenario.json", "--robot", "robot-1", "--fleet", "demo", "--instance", "robot-1", "--rate", "10", "--zenoh-config", "/etc/grip/zenoh/robot-1-plant.json5"]
    networks: ["robot-1-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-1-plant.pem:/etc/grip/tls/robot-1-plant.pem:ro"
      - "./tls/robot-1-plant.key:/etc/grip/tls/robot-1-plant.key:ro"
      - "./scenario.json:/etc/grip/scenario.json:ro"
  robot-1-ingest:
    <<: *grip
    hostname: "robot-1-ingest"
    command: ["grip-ingest", "--instance", "robot-1", "--robot", "robot-1", "--zenoh-config", "/etc/grip/zenoh/robot-1-ingest.json5", "--dt", "0.1"]
    networks: ["robot-1-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-1-ingest.pem:/etc/grip/tls/robot-1-ingest.pem:ro"
      - "./tls/robot-1-ingest.key:/etc/grip/tls/robot-1-ingest.key:ro"
  robot-1-estimator:
    <<: *grip
    hostname: "robot-1-estimator"
    command: ["grip-estimator", "--instance", "robot-1", "--robot", "robot-1", "--zenoh-config", "/etc/grip/zenoh/robot-1-estimator.json5", "--model", "/opt/grip/model", "--handover-timeout-ms", "0"]
    networks: ["robot-1-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-1-estimator.pem:/etc/grip/tls/robot-1-estimator.pem:ro"
      - "./tls/robot-1-estimator.key:/etc/grip/tls/robot-1-estimator.key:ro"
      - "../models/sim-fe:/opt/grip/model:ro"
  robot-1-planner:
    <<: *grip
    hostname: "robot-1-planner"
    command: ["grip-planner", "--instance", "robot-1", "--robot", "robot-1", "--zenoh-config", "/etc/grip/zenoh/robot-1-planner.json5", "--model", "/opt/grip/model", "--scenario", "/etc/grip/scenario.json"]
    networks: ["robot-1-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-1-planner.pem:/etc/grip/tls/robot-1-planner.pem:ro"
      - "./tls/robot-1-planner.key:/etc/grip/tls/robot-1-planner.key:ro"
      - "../models/sim-fe:/opt/grip/model:ro"
      - "./scenario.json:/etc/grip/scenario.json:ro"
  robot-2-router:
    <<: *grip
    hostname: "robot-2-router"
    command: ["grip-router", "--instance", "robot-2", "--watch-uplink", "router", "--zenoh-config", "/etc/grip/zenoh/robot-2-router.json5"]
    networks: ["fleet", "robot-2-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-2.pem:/etc/grip/tls/robot-2.pem:ro"
      - "./tls/robot-2.key:/etc/grip/tls/robot-2.key:ro"
  robot-2-plant:
    <<: *plant
    hostname: "robot-2-plant"
    command: ["python3", "-m", "grip_sim", "run", "--scenario", "/etc/grip/scenario.json", "--robot", "robot-2", "--fleet", "demo", "--instance", "robot-2", "--rate", "10", "--zenoh-config", "/etc/grip/zenoh/robot-2-plant.json5"]
    networks: ["robot-2-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-2-plant.pem:/etc/grip/tls/robot-2-plant.pem:ro"
      - "./tls/robot-2-plant.key:/etc/grip/tls/robot-2-plant.key:ro"
      - "./scenario.json:/etc/grip/scenario.json:ro"
  robot-2-ingest:
    <<: *grip
    hostname: "robot-2-ingest"
    command: ["grip-ingest", "--instance", "robot-2", "--robot", "robot-2", "--zenoh-config", "/etc/grip/zenoh/robot-2-ingest.json5", "--dt", "0.1"]
    networks: ["robot-2-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-2-ingest.pem:/etc/grip/tls/robot-2-ingest.pem:ro"
      - "./tls/robot-2-ingest.key:/etc/grip/tls/robot-2-ingest.key:ro"
  robot-2-estimator:
    <<: *grip
    hostname: "robot-2-estimator"
    command: ["grip-estimator", "--instance", "robot-2", "--robot", "robot-2", "--zenoh-config", "/etc/grip/zenoh/robot-2-estimator.json5", "--model", "/opt/grip/model", "--handover-timeout-ms", "0"]
    networks: ["robot-2-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-2-estimator.pem:/etc/grip/tls/robot-2-estimator.pem:ro"
      - "./tls/robot-2-estimator.key:/etc/grip/tls/robot-2-estimator.key:ro"
      - "../models/sim-fe:/opt/grip/model:ro"
  robot-2-planner:
    <<: *grip
    hostname: "robot-2-planner"
    command: ["grip-planner", "--instance", "robot-2", "--robot", "robot-2", "--zenoh-config", "/etc/grip/zenoh/robot-2-planner.json5", "--model", "/opt/grip/model", "--scenario", "/etc/grip/scenario.json"]
    networks: ["robot-2-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-2-planner.pem:/etc/grip/tls/robot-2-planner.pem:ro"
      - "./tls/robot-2-planner.key:/etc/grip/tls/robot-2-planner.key:ro"
      - "../models/sim-fe:/opt/grip/model:ro"
      - "./scenario.json:/etc/grip/scenario.json:ro"
  robot-3-router:
    <<: *grip
    hostname: "robot-3-router"
    command: ["grip-router", "--instance", "robot-3", "--watch-uplink", "router", "--zenoh-config", "/etc/grip/zenoh/robot-3-router.json5"]
    networks: ["fleet", "robot-3-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-3.pem:/etc/grip/tls/robot-3.pem:ro"
      - "./tls/robot-3.key:/etc/grip/tls/robot-3.key:ro"
  robot-3-plant:
    <<: *plant
    hostname: "robot-3-plant"
    command: ["python3", "-m", "grip_sim", "run", "--scenario", "/etc/grip/scenario.json", "--robot", "robot-3", "--fleet", "demo", "--instance", "robot-3", "--rate", "10", "--zenoh-config", "/etc/grip/zenoh/robot-3-plant.json5", "--ros2-robots", "/etc/grip/ros2-robots.json"]
    networks: ["robot-3-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-3-plant.pem:/etc/grip/tls/robot-3-plant.pem:ro"
      - "./tls/robot-3-plant.key:/etc/grip/tls/robot-3-plant.key:ro"
      - "./scenario.json:/etc/grip/scenario.json:ro"
      - "./ros2-robots.json:/etc/grip/ros2-robots.json:ro"
  robot-3-ingest:
    <<: *grip
    hostname: "robot-3-ingest"
    command: ["grip-ingest", "--instance", "robot-3", "--robot", "robot-3", "--zenoh-config", "/etc/grip/zenoh/robot-3-ingest.json5", "--dt", "0.1", "--ros2-robots", "/etc/grip/ros2-robots.json"]
    networks: ["robot-3-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-3-ingest.pem:/etc/grip/tls/robot-3-ingest.pem:ro"
      - "./tls/robot-3-ingest.key:/etc/grip/tls/robot-3-ingest.key:ro"
      - "./ros2-robots.json:/etc/grip/ros2-robots.json:ro"
  robot-3-estimator:
    <<: *grip
    hostname: "robot-3-estimator"
    command: ["grip-estimator", "--instance", "robot-3", "--robot", "robot-3", "--zenoh-config", "/etc/grip/zenoh/robot-3-estimator.json5", "--model", "/opt/grip/model", "--handover-timeout-ms", "0"]
    networks: ["robot-3-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-3-estimator.pem:/etc/grip/tls/robot-3-estimator.pem:ro"
      - "./tls/robot-3-estimator.key:/etc/grip/tls/robot-3-estimator.key:ro"
      - "../models/sim-fe:/opt/grip/model:ro"
  robot-3-planner:
    <<: *grip
    hostname: "robot-3-planner"
    command: ["grip-planner", "--instance", "robot-3", "--robot", "robot-3", "--zenoh-config", "/etc/grip/zenoh/robot-3-planner.json5", "--model", "/opt/grip/model", "--scenario", "/etc/grip/scenario.json", "--ros2-robots", "/etc/grip/ros2-robots.json"]
    networks: ["robot-3-net"]
    volumes:
      - "./zenoh:/etc/grip/zenoh:ro"
      - "./tls/ca.pem:/etc/grip/tls/ca.pem:ro"
      - "./tls/robot-3-planner.pem:/etc/grip/tls/robot-3-planner.pem:ro"
      - "./tls/robot-3-planner.key:/etc/grip/tls/robot-3-planner.key:ro"
      - "../models/sim-fe:/opt/grip/model:ro"
      - "./scenario.json:/etc/grip/scenario.json:ro"
      - "./ros2-robots.json:/etc/grip/ros2-robots.json:ro"
  prometheus:
    <<: *monitoring
    hostname: "prometheus"
    command: ["prometheus", "--config.file=/etc/prometheus/prometheus.yml", "--storage.tsdb.path=/tmp/prometheus", "--web.listen-address=0.0.0.0:9090"]
    networks: ["operator"]
    volumes:
      - "./prometheus:/etc/prometheus:ro"
      - "./tls/gateway.token:/etc/grip/tls/gateway.token:ro"
    profiles: ["monitoring"]
    ports: ["127.0.0.1:9090:9090"]

networks:
  fleet: {}
  operator: {}
  robot-1-net:
    internal: true
  robot-2-net:
    internal: true
  robot-3-net:
    internal: true
