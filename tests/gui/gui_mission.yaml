# The browser tests' mission: transit_demo's start, a long transit north (400 m: the run outlasts the tests'
# manual driving and injections) and one obstacle well east of the path (the map draws it with its safety
# circle; the vehicle never comes near it).
name: gui_mission
seed: 14
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036902, east: 570128, depth: 12}
  end: {north: 7037292, east: 570128, depth: 12}
  operations: []
world:
  seabed_depth: 40
  obstacles:
    - {id: 1, north: 7036915, east: 570140, depth: 12, diameter: 2}
events: []
limits: {sim_time_s: 3000}
