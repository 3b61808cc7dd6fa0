# transit_demo's mission under a current, with the target, vessel and dock placed and a scripted fault
# at every kind Verdandi applies: a scenario to watch the simulator's events in the run summary.
name: verdandi_faults
seed: 4
vehicle:
  start: {north: 7036892, east: 570128, depth: 10, heading: 0}
  battery: {initial_soc: 0.9, low_threshold: 0.25}
mission:
  operation_site: {north: 7036902, east: 570125, depth: 15}
  end: {north: 7036932, east: 570112, depth: 0}
  operations: []
world:
  seabed_depth: 40
  seabed_slope: {north: 0.05, east: 0.0}
  obstacles: []
  current: {north: 0.05, east: -0.03, gauss_markov: {sigma_mps: 0.01, time_constant_s: 120}}
  target: {north: 7036906, east: 570125, depth: 17}
  vessel: {north: 7036880, east: 570140}
  dock: {north: 7036940, east: 570100, depth: 20}
events:
  - {at_s: 20, event: sensor_dropout, sensor: usbl, duration_s: 15}
  - {at_s: 40, event: sensor_nan, sensor: depth, duration_s: 2}
  - {at_s: 50, event: cable_snag, duration_s: 3}  # shorter than the 5 s confirmation: no hand-over to manual
  - {when: {near: [7036902, 570125, 15], within_m: 3}, event: low_battery}
  - {at_s: 120, event: current_change, current: {north: 0.02, east: 0.02}}
  - {at_s: 130, event: new_obstacle, obstacle: {id: 3, north: 7036960, east: 570100, depth: 10, diameter: 2}}
  - {at_s: 140, event: thruster_failure, thruster: 1, duration_s: 10}
  - {at_s: 150, event: goal_change, end: {north: 7036932, east: 570112, depth: 0}}
limits: {sim_time_s: 1200}
expect:
  # The short snag is confirmed as a false alarm (tension clears within 5 s): the mission carries on.
  completed: true
  end_state: completed
  collisions: 0
  final_position_error_m: {le: 1.0}
  actions_include: [Launch, Descent, CableTension, Operation, Transit, Descent]
  replans_include: [goal_change]
