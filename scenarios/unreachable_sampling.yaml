# An unreachable goal (issue 6): the sampling region sits inside a closed ring of known obstacles, so the
# A* path planner finds no path. The mission must end safely: no collision, the vehicle keeps station, the
# summary says completed: false, end_state: failed, and why.
name: unreachable_sampling
seed: 5
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036902, east: 570125, depth: 15}
  end: {north: 7036932, east: 570112, depth: 0}
  operations:
    - sampling: {center: [7036915.0, 570118.0, 15], radius: 1}
world:
  seabed_depth: 40
  known_obstacles:
    - {id: 1, north: 7036919.00, east: 570118.00, depth: 15, diameter: 3}
    - {id: 2, north: 7036918.46, east: 570120.00, depth: 15, diameter: 3}
    - {id: 3, north: 7036917.00, east: 570121.46, depth: 15, diameter: 3}
    - {id: 4, north: 7036915.00, east: 570122.00, depth: 15, diameter: 3}
    - {id: 5, north: 7036913.00, east: 570121.46, depth: 15, diameter: 3}
    - {id: 6, north: 7036911.54, east: 570120.00, depth: 15, diameter: 3}
    - {id: 7, north: 7036911.00, east: 570118.00, depth: 15, diameter: 3}
    - {id: 8, north: 7036911.54, east: 570116.00, depth: 15, diameter: 3}
    - {id: 9, north: 7036913.00, east: 570114.54, depth: 15, diameter: 3}
    - {id: 10, north: 7036915.00, east: 570114.00, depth: 15, diameter: 3}
    - {id: 11, north: 7036917.00, east: 570114.54, depth: 15, diameter: 3}
    - {id: 12, north: 7036918.46, east: 570116.00, depth: 15, diameter: 3}
limits: {sim_time_s: 600}
expect:
  completed: false
  end_state: failed
  collisions: 0
  actions_include: [Launch, Descent, Transit, Operation]
