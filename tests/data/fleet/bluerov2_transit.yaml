# The fleet test's second vehicle (tests/rov/test_fleet.py): transit_demo's mission flown by a BlueROV2 Heavy
# (common/vehicles/bluerov2_heavy.yaml), 15 m east of transit_demo's Minerva, so the two tracks in the fleet's
# figures are apart. Not in scenarios/: the scenario library would run it on its own too (CI time).
name: fleet_bluerov2_transit
seed: 2
vehicle: {model: bluerov2_heavy, start: {north: 7036892, east: 570143, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036902, east: 570140, depth: 15}
  end: {north: 7036932, east: 570127, depth: 0}
  operations: []
world:
  seabed_depth: 40
  obstacles: []
events: []
limits: {sim_time_s: 1200}
expect:
  completed: true
  end_state: completed
  collisions: 0
  final_position_error_m: {le: 1.0}
  actions_include: [Launch, Descent, Transit, Operation, Transit, Descent]
