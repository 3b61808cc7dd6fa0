# Frigg smoke test (issue 6): mapping, a low battery during it (Charging at the dock first, then the
# mapping resumes), then sampling along an A* path round a known obstacle, then home.
name: frigg_smoke
seed: 3
vehicle:
  start: {north: 7036892, east: 570128, depth: 10, heading: 0}
  battery: {initial_soc: 1.0, low_threshold: 0.2, capacity_wh: 300}
mission:
  operation_site: {north: 7036902, east: 570125, depth: 15}
  end: {north: 7036932, east: 570112, depth: 0}
  supervision: run_lookahead
  global_method: hps
  local_method: ffs
  charge_until_soc: 0.6
  operations:
    - mapping: {waypoints: [[7036902, 570125, 15], [7036908, 570125, 15], [7036908, 570131, 15], [7036902, 570131, 15]]}
    - sampling: {center: [7036915, 570118, 15], radius: 2}
world:
  seabed_depth: 30
  dock: {north: 7036885, east: 570135, depth: 27, heading: 0}
  known_obstacles:
    - {id: 1, north: 7036910, east: 570122, depth: 15, diameter: 1.5}
  obstacles: []
events:
  - {at_s: 120, event: low_battery}
limits: {sim_time_s: 2400}
