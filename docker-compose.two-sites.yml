# Two sites, two zenoh routers (docs/deployment.md, "vessel + subsea"): the vehicle side (Verdandi, or the
# vehicle's own computer, and the VSLAM feed) behind router-subsea; the vessel (Njord, Frigg, the monitor)
# behind router-vessel; the two routers linked over the `tether` network, the only network both sites
# share. No service can reach the other site's router: everything between the sites goes router to router,
# as it does across a real tether. Runs scenarios/transit_demo.yaml in lockstep, like docker-compose.yml.
#
#   docker compose -f docker-compose.two-sites.yml up --build -d
#   docker compose -f docker-compose.two-sites.yml wait monitor        # exit code: the monitor's
#   docker compose -f docker-compose.two-sites.yml cp monitor:/app/runs/two-sites ./runs
#   docker compose -f docker-compose.two-sites.yml down
#
# Start order does not matter: the clients retry their router for ever (--connect-timeout-s -1) and
# router-subsea retries router-vessel (zenohd retries its connect endpoints), and Verdandi does not tick
# until Njord, Frigg, the feed and the monitor have declared their liveliness tokens, which reach it
# through both routers. On a real installation each half runs on its own host: put router-vessel's
# address on the tether in router-subsea's --connect and drop the `tether` network.

x-rov-service: &rov-service
  image: rov-autonomy:local
  build:
    context: .
    dockerfile: Dockerfile
  init: true
  restart: "on-failure:3"
  environment:
    ROV_LOG: INFO

services:
  router-vessel:
    # zenohd, in step with the eclipse-zenoh Python package (1.10.x)
    image: eclipse/zenoh:1.10.0
    init: true
    restart: "on-failure:3"
    command: ["--no-multicast-scouting", "--listen", "tcp/0.0.0.0:7447"]
    networks: [vessel, tether]
    ports: ["127.0.0.1:7447:7447/tcp"] # a client on the vessel's host can watch rov/<vehicle>/**

  router-subsea:
    image: eclipse/zenoh:1.10.0
    init: true
    restart: "on-failure:3"
    # the link to the vessel: this router connects, the vessel's listens (the vehicle dials home)
    command: ["--no-multicast-scouting", "--listen", "tcp/0.0.0.0:7447", "--connect", "tcp/router-vessel:7447"]
    networks: [subsea, tether]
    depends_on: [router-vessel]

  verdandi:
    <<: *rov-service
    networks: [subsea]
    depends_on: [router-subsea]
    command:
      ["python", "-m", "services.verdandi_sim", "--scenario", "scenarios/transit_demo.yaml", "--exit-on-finish",
       "--also-wait", "monitor",
       "--connect", "tcp/router-subsea:7447", "--connect-timeout-s", "-1"]

  vslam:
    # the feed works on the vehicle's camera images: subsea, beside the camera
    <<: *rov-service
    networks: [subsea]
    depends_on: [router-subsea]
    command:
      ["python", "-m", "services.vslam_obstacles",
       "--connect", "tcp/router-subsea:7447", "--connect-timeout-s", "-1"]

  njord:
    <<: *rov-service
    networks: [vessel]
    depends_on: [router-vessel]
    command:
      ["python", "-m", "services.njord_control",
       "--connect", "tcp/router-vessel:7447", "--connect-timeout-s", "-1"]

  frigg:
    <<: *rov-service
    networks: [vessel]
    depends_on: [router-vessel]
    command:
      ["python", "-m", "services.frigg_autonomy", "--state-dir", "/tmp/frigg-state",
       "--connect", "tcp/router-vessel:7447", "--connect-timeout-s", "-1"]

  monitor:
    <<: *rov-service
    restart: "no" # it judges one run; a new one would judge half of it
    networks: [vessel]
    depends_on: [router-vessel]
    command:
      ["rov", "monitor", "--scenario", "scenarios/transit_demo.yaml", "--connect", "tcp/router-vessel:7447",
       "--out", "runs/two-sites"]
    volumes: ["runs:/app/runs"]

networks:
  vessel: {}
  subsea: {}
  tether: {}

volumes:
  runs: {}
