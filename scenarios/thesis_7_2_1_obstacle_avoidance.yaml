# Thesis section 7.2.1 (figs 7.2, 7.3): reactive obstacle avoidance during Transit.
# Start and end are the thesis's; the four "unknown" obstacles are table 7.5. The thesis does not give the
# operation site: (7036898, 570124, 15), 1.6 m west of the straight start-end line, is chosen so the return
# Transit at 15 m tells the thesis's story: obstacle 1 blocks the way and is avoided first; obstacle 2 is met
# while still avoiding 1 (the waypoint is re-aimed at it, the nearer one); the temporary waypoint is reached and
# the Transit resumes; obstacle 3 is met a few seconds later and avoided; obstacle 4 stays more than 5 m from
# the whole trajectory. No operation is requested, so Operation finishes as soon as the site is reached.
# (The lead's first choice, (7036900, 570120, 15), threaded the gap between 1 and 2 and met 2 first.)
# Two ObstacleAvoidance episodes are expected (1 with 2, then 3); tests/test_reactive.py checks the same story
# step by step on a kinematic vehicle, including that there are exactly two.
name: thesis_7_2_1_obstacle_avoidance
seed: 721
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036898, east: 570124, depth: 15}
  end: {north: 7036932, east: 570112, depth: 0}
  operations: []
world:
  seabed_depth: 40
  obstacles:
    - {id: 1, north: 7036914, east: 570120, depth: 15, diameter: 2}
    - {id: 2, north: 7036912, east: 570114, depth: 15, diameter: 1}
    - {id: 3, north: 7036922, east: 570112, depth: 15, diameter: 1}
    - {id: 4, north: 7036926, east: 570125, depth: 15, diameter: 2}
limits: {sim_time_s: 1200}
expect:
  completed: true
  end_state: completed
  obstacles_detected: [1, 2, 3]
  obstacles_not_detected: [4]
  collisions: 0
  min_clearance_m: {gt: 0.5}
  final_position_error_m: {le: 1.0}
  actions_include: [Launch, Descent, Transit, Operation, Transit, ObstacleAvoidance, ObstacleAvoidance, Descent]
  max_speed_mps: {le: 0.4}
