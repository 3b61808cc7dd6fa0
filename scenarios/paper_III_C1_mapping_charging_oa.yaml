# OCEANS'20 paper section III-C1 (fig. 11, tables II and III): Mapping with Charging and reactive obstacle
# avoidance. Start (7036892, 570128, 10), mapping waypoints of table III, dock (7036882, 570140, 27), the two
# obstacles of table II. Not given in the paper, chosen here: the end (7036886, 570118, 5), west of obstacle 2, so
# the return Transit from the last mapping waypoint runs into obstacle 2 (obstacle 1 lies on the first mapping
# leg), and both obstacles are met and avoided reactively; the battery set low near the third mapping waypoint,
# the dock heading north, the seabed at 28 m.
name: paper_III_C1_mapping_charging_oa
seed: 331
vehicle:
  start: {north: 7036892, east: 570128, depth: 10, heading: 0}
  # Battery numbers are assumptions (Minerva is tethered): small enough that Charging takes minutes.
  battery: {initial_soc: 0.8, low_threshold: 0.2, capacity_wh: 200}
mission:
  operation_site: {north: 7036912, east: 570143, depth: 15}
  end: {north: 7036886, east: 570118, depth: 5}
  supervision: run_lazy_lookahead  # chosen: this run exercises Run-Lazy-Lookahead (thesis 3.2) end to end
  charge_until_soc: 0.6
  operations:
    - mapping:
        waypoints:
          - [7036912, 570143, 15]
          - [7036887, 570143, 15]
          - [7036887, 570138, 15]
          - [7036912, 570138, 15]
          - [7036912, 570133, 15]
          - [7036887, 570133, 15]
world:
  seabed_depth: 28
  dock: {north: 7036882, east: 570140, depth: 27, heading: 0}
  obstacles:
    - {id: 1, north: 7036900, east: 570144, depth: 15, diameter: 2}
    - {id: 2, north: 7036886, east: 570125, depth: 15, diameter: 2}
events:
  - {when: {near: [7036887, 570138, 15], within_m: 1.5}, event: low_battery}
limits: {sim_time_s: 2400}
expect:
  completed: true
  end_state: completed
  obstacles_detected: [1, 2]
  collisions: 0
  min_clearance_m: {gt: 0.5}
  final_position_error_m: {le: 1.0}
  # actions as started (one resumed after a reactive stretch is not started again): obstacle 1 avoided during
  # Mapping, obstacle 2 during the return Transit
  actions_include:
    [Launch, Descent, Transit, Mapping, ObstacleAvoidance, Charging, Mapping, Transit, ObstacleAvoidance, Descent]
  # the sub-planner's replans: Charging first on the low battery, then what is left once charged
  replans_include: [low_battery, charged]
