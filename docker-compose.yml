# A zenoh router and the four rov-autonomy services, one container each, running
# scenarios/transit_demo.yaml in lockstep, plus `rov monitor`, which writes the run's summary.json
# into the `runs` volume (docker compose cp monitor:/app/runs/compose ./runs to fetch it).
#
#   docker compose up --build -d && docker compose wait monitor   # exit code: the monitor's
#   docker compose cp monitor:/app/runs/compose ./runs && docker compose down
#
# Start order does not matter: every service retries the router for ever (--connect-timeout-s -1), and
# Verdandi does not tick until Njord, Frigg, the VSLAM feed and the monitor have declared their
# liveliness tokens. Verdandi and the monitor exit when the run ends (0 if the mission completed).
# A crashed service (or router) is restarted by docker, on failure, at most 3 times (`restart:
# "on-failure:3"`), as `rov run` does; the monitor is not (it judges the run and must not start over).
# Not with --abort-on-container-exit / --exit-code-from: compose then stops everything at the first exit
# and no restart happens (the two are incompatible by design), hence `up -d` and `wait monitor`.
# A Verdandi that exits 1 (mission not completed) is restarted too; the run is over by then (the monitor
# has exited), so `docker compose down` ends it.
# To run another scenario, put it in scenarios/ and change the --scenario argument of all four services.
# The `gui` service is the operator station (rov gui) on http://127.0.0.1:8080/; it takes no part in the
# lockstep (Verdandi does not wait for it), so it can be opened at any time of the run.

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
    restart: "on-failure:3" # clients reconnect by themselves
    expose: ["7447"]
    ports: ["127.0.0.1:7447:7447/tcp"] # so a client on the host can watch: rov/<vehicle>/**

  verdandi:
    <<: *rov-service
    restart: "on-failure:3"
    command:
      ["python", "-m", "services.verdandi_sim", "--scenario", "scenarios/transit_demo.yaml", "--exit-on-finish",
       "--also-wait", "monitor",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]

  njord:
    <<: *rov-service
    restart: "on-failure:3"
    command:
      ["python", "-m", "services.njord_control", "--scenario", "scenarios/transit_demo.yaml",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]

  frigg:
    <<: *rov-service
    restart: "on-failure:3"
    # the mission journal lives in the container, so a restarted Frigg (same container) resumes the mission;
    # `docker compose down` between runs removes it with the container
    command:
      ["python", "-m", "services.frigg_autonomy", "--scenario", "scenarios/transit_demo.yaml",
       "--state-dir", "/tmp/frigg-state",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]

  vslam:
    <<: *rov-service
    restart: "on-failure:3"
    command:
      ["python", "-m", "services.vslam_obstacles", "--scenario", "scenarios/transit_demo.yaml",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]

  monitor:
    <<: *rov-service
    command:
      ["rov", "monitor", "--scenario", "scenarios/transit_demo.yaml", "--connect", "tcp/router:7447",
       "--out", "runs/compose"]
    volumes: ["runs:/app/runs"]

  gui:
    # the operator station (rov gui): http://127.0.0.1:8080/ on the host. Inside the container it must bind
    # 0.0.0.0 to be reachable, hence --allow-remote; the published port stays on the host's loopback.
    <<: *rov-service
    restart: "on-failure:3"
    command:
      ["rov", "gui", "--http", "0.0.0.0:8080", "--allow-remote",
       "--connect", "tcp/router:7447", "--connect-timeout-s", "-1"]
    ports: ["127.0.0.1:8080:8080/tcp"]

volumes:
  runs: {}
