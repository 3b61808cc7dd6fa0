name: transit_demo
seed: 1
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036902, east: 570125, depth: 15}
  end: {north: 7036932, east: 570112, depth: 0}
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
  max_speed_mps: {le: 0.35}
  actions_include: [Launch, Descent, Transit, Operation, Transit, Descent]
