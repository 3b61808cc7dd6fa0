# Thesis section 7.3.2, the alternative run (figs 7.11-7.13): the same mapping (table 7.7) and charging station,
# another end position and another charging moment. Not given in the thesis, chosen here: the end at
# (7036920, 570150, 0), and the battery set low on the way from the fifth mapping waypoint to the sixth, when
# the vehicle is within 1.5 m of (7036905, 570133, 15) (3.8 m off the line of the first Transit, which passes
# east 570133 too, so the event cannot fire before Mapping).
name: thesis_7_3_2_mapping_charging_alt
seed: 7322
vehicle:
  start: {north: 7036892, east: 570128, depth: 10, heading: 0}
  # Battery numbers are assumptions (Minerva is tethered): small enough that Charging takes minutes.
  battery: {initial_soc: 0.8, low_threshold: 0.2, capacity_wh: 200}
mission:
  operation_site: {north: 7036912, east: 570143, depth: 15}
  end: {north: 7036920, east: 570150, depth: 0}
  supervision: run_concurrent_lookahead  # chosen: this run exercises Run-Concurrent-Lookahead end to end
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
  dock: {north: 7036875, east: 570135, depth: 27, heading: 0}
events:
  - {when: {near: [7036905, 570133, 15], within_m: 1.5}, event: low_battery}
limits: {sim_time_s: 2400}
expect:
  completed: true
  end_state: completed
  collisions: 0
  final_position_error_m: {le: 1.0}
  actions_include: [Launch, Descent, Transit, Mapping, Charging, Mapping, Transit, Descent]
  # the sub-planner's replans: Charging first on the low battery, then what is left once charged
  replans_include: [low_battery, charged]
