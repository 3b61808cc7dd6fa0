# OCEANS'20 paper section III-B (fig. 10, table I): reactive obstacle avoidance during Transit, the three
# obstacles of table I. Start and end as in thesis 7.2.1 (the paper's run is the same experiment); the
# operation site (not given) is the one chosen for thesis_7_2_1_obstacle_avoidance, (7036898, 570124, 15), so
# the return Transit tells the paper's story: obstacle 01 is avoided first, 02 is met before the waypoint for
# 01 is reached (re-aim), and 03 is met after the waypoint for 02 is reached: two avoidance episodes.
name: paper_III_B_obstacle_avoidance
seed: 32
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
limits: {sim_time_s: 1200}
expect:
  completed: true
  end_state: completed
  obstacles_detected: [1, 2, 3]
  collisions: 0
  min_clearance_m: {gt: 0.5}
  final_position_error_m: {le: 1.0}
  actions_include: [Launch, Descent, Transit, Operation, Transit, ObstacleAvoidance, ObstacleAvoidance, Descent]
