# Thesis section 7.3.2 (figs 7.8-7.10): global navigation and local operation, Mapping of table 7.7 with
# Charging at the station (7036875, 570135, 27) when the battery is set low during mapping (at eta_c).
# Not given in the thesis, chosen here: the operation site is the first mapping waypoint; the end is above the
# start at 5 m; eta_c is the third mapping waypoint (low battery when the vehicle is within 1.5 m of it); the
# dock faces north; the seabed is at 28 m so the dock sits on it.
name: thesis_7_3_2_mapping_charging
seed: 732
vehicle:
  start: {north: 7036892, east: 570128, depth: 10, heading: 0}
  # Battery numbers are assumptions (Minerva is tethered): small enough that Charging takes minutes.
  battery: {initial_soc: 0.8, low_threshold: 0.2, capacity_wh: 200}
mission:
  operation_site: {north: 7036912, east: 570143, depth: 15}
  end: {north: 7036892, east: 570128, depth: 5}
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
  - {when: {near: [7036887, 570138, 15], within_m: 1.5}, event: low_battery}
limits: {sim_time_s: 2400}
expect:
  completed: true
  end_state: completed
  collisions: 0
  final_position_error_m: {le: 1.0}
  actions_include: [Launch, Descent, Transit, Mapping, Charging, Mapping, Transit, Descent]
  # the sub-planner's replans: Charging first on the low battery, then what is left once charged
  replans_include: [low_battery, charged]
