# A zenoh router and the four rov-autonomy services, one container each, running
# scenarios/transit_demo.yaml in lockstep, plus `rov monitor`, which writes the run's summary.json
# into the `runs` volume (docker compose cp monitor:/app/runs/compose ./runs to fetch it).
#
#   docker compose up --build --abort-on-container-exit --exit-code-from monitor
#
# Start order does not matter: every service retries the router for ever (--connect-timeout-s -1), and
# Verdandi does not tick until Njord, Frigg, the VSLAM feed and the monitor have declared their
# liveliness tokens. Verdandi and the monitor exit when the run ends (0 if the mission completed);
# --abort-on-container-exit then stops the rest.
# To run another scenario, put it in scenarios/ and change the --scenario argument of all four services.

x-rov-service: &rov-service
  image: rov-autonomy:local
  build:
    context: .
    dockerfile: Dockerfile
  depends_on: [router]
  init: true
  environment:
    ROV_LOG: INFO

services:
  router:
    # zenohd; keep the tag in step with the eclipse-zenoh Python package (1.10.x).
    image: eclipse/zenoh:1.10.0
    init: true # zenohd ignores SIGTERM as PID 1
    command: ["--no-multicast-scouting", "--listen", "tcp/0.0.0.0:7447"]
    expose: ["7447"]
    ports: ["127.0.0.1:7447:7447/tcp"] # so a client on the host can watch: rov/<vehicle>/**

  verdandi:
    <<: *rov-service
    command:
      ["python", "-m", "services.verdandi_sim", "--scenario", "scenarios/transit_demo.yaml", "--exit-on-finish",
       "--also-wait", "monitor",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]

  njord:
    <<: *rov-service
    command:
      ["python", "-m", "services.njord_control", "--scenario", "scenarios/transit_demo.yaml",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]

  frigg:
    <<: *rov-service
    command:
      ["python", "-m", "services.frigg_autonomy", "--scenario", "scenarios/transit_demo.yaml",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]

  vslam:
    <<: *rov-service
    command:
      ["python", "-m", "services.vslam_obstacles", "--scenario", "scenarios/transit_demo.yaml",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]

  monitor:
    <<: *rov-service
    command:
      ["rov", "monitor", "--scenario", "scenarios/transit_demo.yaml", "--connect", "tcp/router:7447",
       "--out", "runs/compose"]
    volumes: ["runs:/app/runs"]

volumes:
  runs: {}
