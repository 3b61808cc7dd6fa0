# Thesis section 7.4.1 (figs 7.14-7.16): the full mission, global navigation and local operation with obstacle
# avoidance: Mapping (table 7.7) with Charging on low battery, Sampling in the region centred at
# (7036920, 570112, 15) with radius 5 m, the four "unknown" obstacles of table 7.9 met during Mapping (1),
# Sampling (2, path replanned) and the return Transit (3, then 4 while still avoiding 3).
# Not given in the thesis, chosen here: the charging station of section 7.3.2 (7036875, 570135, 27); the low
# battery near the second mapping waypoint (eta_c); the seabed at 28 m; the end (7036880, 570108, 5): Sampling
# ends on the region's edge near (7036916.6, 570114.9), due north of obstacle 3, so the return Transit's straight
# line passes 2.2 m from obstacle 3's centre (inside its 2.5 m danger radius: reactive avoidance, passing west of
# it) and then within the feed's range of obstacle 4, which is detected and passed without a manoeuvre. (The
# thesis's re-aim from 3 to 4 needs 4 nearer than 3 while still avoiding 3; from a start due north of 3 no end
# position gives that with this OA geometry, so 4 is only met, not avoided.)
name: thesis_7_4_1_full_mission
seed: 741
vehicle:
  start: {north: 7036892, east: 570128, depth: 10, heading: 0}
  # Battery numbers are assumptions (Minerva is tethered): small enough that Charging takes minutes.
  battery: {initial_soc: 0.8, low_threshold: 0.2, capacity_wh: 200}
mission:
  operation_site: {north: 7036912, east: 570143, depth: 15}
  end: {north: 7036880, east: 570108, depth: 5}
  # 0.8 (assumed): the rest of the mission after Charging uses ~90 Wh, so the battery does not go low again.
  charge_until_soc: 0.8
  operations:
    - mapping:
        waypoints:
          - [7036912, 570143, 15]
          - [7036887, 570143, 15]
          - [7036887, 570138, 15]
          - [7036912, 570138, 15]
          - [7036912, 570133, 15]
          - [7036887, 570133, 15]
    - sampling: {center: [7036920, 570112, 15], radius: 5}
world:
  seabed_depth: 28
  dock: {north: 7036875, east: 570135, depth: 27, heading: 0}
  obstacles:
    - {id: 1, north: 7036900, east: 570144, depth: 15, diameter: 2}
    - {id: 2, north: 7036907, east: 570120, depth: 15, diameter: 1}
    - {id: 3, north: 7036900, east: 570114, depth: 15, diameter: 1}
    - {id: 4, north: 7036893, east: 570105, depth: 15, diameter: 2}
events:
  - {when: {near: [7036887, 570143, 15], within_m: 1.5}, event: low_battery}
limits: {sim_time_s: 3000}
expect:
  completed: true
  end_state: completed
  obstacles_detected: [1, 2, 3, 4]
  collisions: 0
  min_clearance_m: {gt: 0.5}
  final_position_error_m: {le: 1.0}
  # obstacle 1 avoided reactively during Mapping, Charging, Sampling (its path replanned round obstacle 2), and
  # obstacle 3 avoided reactively during the return Transit
  # (actions as started: an action that resumes after a reactive stretch is not started again)
  actions_include:
    [Launch, Descent, Transit, Mapping, ObstacleAvoidance, Charging, Mapping, Sampling, Transit, ObstacleAvoidance,
     Descent]
  replans_include: [low_battery, charged, obstacle_on_path]
