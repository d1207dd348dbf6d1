# The grip fleet: a Zenoh router, the registry, and per robot an on-board
# router, the MuJoCo plant, ingest, estimator and planner.
# Rendered by `grip deploy render --robots 3` (deploy/fleet up runs it;
# ROBOTS=N deploy/fleet up for another N);
# edit the renderer (services/grip/src/deploy.rs), not this file.
version: "2.4"

x-grip: &grip
  image: "grip:local"
  environment:
    GRIP_FLEET: "demo"
    RUST_LOG: "info"
  volumes:
    - "./tls:/etc/grip/tls:ro"
    - "./zenoh:/etc/grip/zenoh:ro"
    - "./scenario.json:/etc/grip/scenario.json:ro"
    - "../models/sim-fe:/opt/grip/model:ro"
  restart: "on-failure"

x-plant: &plant
  image: "grip-plant:local"
  volumes:
    - "./tls:/etc/grip/tls:ro"
    - "./zenoh:/etc/grip/zenoh:ro"
    - "./scenario.json:/etc/grip/scenario.json:ro"
  restart: "on-failure"

services:
  router:
    <<: *grip
    hostname: "router"
    command: ["grip-router", "--instance", "router", "--rest", "0.0.0.0:8000", "--zenoh-config", "/etc/grip/zenoh/router.json5"]
    networks: ["fleet"]
    ports: ["127.0.0.1:7447:7447", "127.0.0.1:8000:8000"]
  registry:
    <<: *grip
    hostname: "registry"
    command: ["grip-registry", "--instance", "registry", "--db", "/var/lib/grip/registry.redb", "--model", "0fe8347bb78a597c86382b4694b4a3fb", "--zenoh-config", "/etc/grip/zenoh/registry.json5"]
    networks: ["fleet"]
    volumes:
      - "./tls:/etc/grip/tls:ro"
      - "./zenoh:/etc/grip/zenoh:ro"
      - "registry-data:/var/lib/grip"
  robot-1-router:
    <<: *grip
    hostname: "robot-1-router"
    command: ["grip-router", "--instance", "robot-1", "--zenoh-config", "/etc/grip/zenoh/robot-1-router.json5"]
    networks: ["fleet", "robot-1-net"]
  robot-1-plant:
    <<: *plant
    hostname: "robot-1-plant"
    command: ["python3", "-m", "grip_sim", "run", "--scenario", "/etc/grip/scenario.json", "--robot", "robot-1", "--fleet", "demo", "--instance", "robot-1", "--rate", "10", "--zenoh-config", "/etc/grip/zenoh/robot-1.json5"]
    networks: ["robot-1-net"]
  robot-1-ingest:
    <<: *grip
    hostname: "robot-1-ingest"
    command: ["grip-ingest", "--instance", "robot-1", "--robot", "robot-1", "--zenoh-config", "/etc/grip/zenoh/robot-1.json5", "--dt", "0.1"]
    networks: ["robot-1-net"]
  robot-1-estimator:
    <<: *grip
    hostname: "robot-1-estimator"
    command: ["grip-estimator", "--instance", "robot-1", "--robot", "robot-1", "--zenoh-config", "/etc/grip/zenoh/robot-1.json5", "--model", "/opt/grip/model"]
    networks: ["robot-1-net"]
  robot-1-planner:
    <<: *grip
    hostname: "robot-1-planner"
    command: ["grip-planner", "--instance", "robot-1", "--robot", "robot-1", "--zenoh-config", "/etc/grip/zenoh/robot-1.json5", "--model", "/opt/grip/model", "--scenario", "/etc/grip/scenario.json"]
    networks: ["robot-1-net"]
  robot-2-router:
    <<: *grip
    hostname: "robot-2-router"
    command: ["grip-router", "--instance", "robot-2", "--zenoh-config", "/etc/grip/zenoh/robot-2-router.json5"]
    networks: ["fleet", "robot-2-net"]
  robot-2-plant:
    <<: *plant
    hostname: "robot-2-plant"
    command: ["python3", "-m", "grip_sim", "run", "--scenario", "/etc/grip/scenario.json", "--robot", "robot-2", "--fleet", "demo", "--instance", "robot-2", "--rate", "10", "--zenoh-config", "/etc/grip/zenoh/robot-2.json5"]
    networks: ["robot-2-net"]
  robot-2-ingest:
    <<: *grip
    hostname: "robot-2-ingest"
    command: ["grip-ingest", "--instance", "robot-2", "--robot", "robot-2", "--zenoh-config", "/etc/grip/zenoh/robot-2.json5", "--dt", "0.1"]
    networks: ["robot-2-net"]
  robot-2-estimator:
    <<: *grip
    hostname: "robot-2-estimator"
    command: ["grip-estimator", "--instance", "robot-2", "--robot", "robot-2", "--zenoh-config", "/etc/grip/zenoh/robot-2.json5", "--model", "/opt/grip/model"]
    networks: ["robot-2-net"]
  robot-2-planner:
    <<: *grip
    hostname: "robot-2-planner"
    command: ["grip-planner", "--instance", "robot-2", "--robot", "robot-2", "--zenoh-config", "/etc/grip/zenoh/robot-2.json5", "--model", "/opt/grip/model", "--scenario", "/etc/grip/scenario.json"]
    networks: ["robot-2-net"]
  robot-3-router:
    <<: *grip
    hostname: "robot-3-router"
    command: ["grip-router", "--instance", "robot-3", "--zenoh-config", "/etc/grip/zenoh/robot-3-router.json5"]
    networks: ["fleet", "robot-3-net"]
  robot-3-plant:
    <<: *plant
    hostname: "robot-3-plant"
    command: ["python3", "-m", "grip_sim", "run", "--scenario", "/etc/grip/scenario.json", "--robot", "robot-3", "--fleet", "demo", "--instance", "robot-3", "--rate", "10", "--zenoh-config", "/etc/grip/zenoh/robot-3.json5"]
    networks: ["robot-3-net"]
  robot-3-ingest:
    <<: *grip
    hostname: "robot-3-ingest"
    command: ["grip-ingest", "--instance", "robot-3", "--robot", "robot-3", "--zenoh-config", "/etc/grip/zenoh/robot-3.json5", "--dt", "0.1"]
    networks: ["robot-3-net"]
  robot-3-estimator:
    <<: *grip
    hostname: "robot-3-estimator"
    command: ["grip-estimator", "--instance", "robot-3", "--robot", "robot-3", "--zenoh-config", "/etc/grip/zenoh/robot-3.json5", "--model", "/opt/grip/model"]
    networks: ["robot-3-net"]
  robot-3-planner:
    <<: *grip
    hostname: "robot-3-planner"
    command: ["grip-planner", "--instance", "robot-3", "--robot", "robot-3", "--zenoh-config", "/etc/grip/zenoh/robot-3.json5", "--model", "/opt/grip/model", "--scenario", "/etc/grip/scenario.json"]
    networks: ["robot-3-net"]

networks:
  fleet: {}
  robot-1-net:
    internal: true
  robot-2-net:
    internal: true
  robot-3-net:
    internal: true

volumes:
  registry-data: {}
