# Issue 13, "a sensor freezes": the depth sensor repeats its last value for 15 s mid-transit (a hung
# driver). Njord's observer must notice (sensor_frozen, subject depth), drop the sensor until it moves
# again, and the mission must still complete without the vehicle straying (the excursion is measured
# until the alarm clears, or 30 s). A sim event: Verdandi applies it at exactly at_s, so this one is
# deterministic in lockstep.
name: fault_sensor_freeze
seed: 5
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036902, east: 570125, depth: 15}
  end: {north: 7036932, east: 570112, depth: 0}
  operations: []
world:
  seabed_depth: 40
  obstacles: []
events:
  - {at_s: 50, event: freeze_sensor, sensor: depth, duration_s: 15}
limits: {sim_time_s: 1200}
expect:
  completed: true
  end_state: completed
  collisions: 0
  final_position_error_m: {le: 1.0}
  faults_detected: [sensor_frozen/depth]
  actions_include: [Launch, Descent, Transit, Operation, Transit, Descent]
