# Thesis section 7.3.1 (figs 7.6, 7.7): sonar tracking, then camera tracking, during Transit.
# The thesis's numbers: table 7.6's estimated target (7036910, 570138, 15) is mission.target, the estimate the
# mission plans with; the mission starts at 10 m depth and descends; sonar detects the target first (the longer
# range), then the camera, whose fix outranks the sonar's; every target update replans; the vehicle ends close
# to the camera-detected position (7036900, 570152, 15).
# Chosen here: the thesis set its sonar and camera fixes by hand (sonar (7036905, 570145, 15), 8.6 m from the
# camera's); our detectors measure the true target with noise, so world.target is table 7.6's camera position
# and the sonar's fixes scatter around it (0.3 m + 3 % of range) instead of sitting 8.6 m off. The start is that
# of section 7.2.1 (the thesis gives only its depth); the sonar's range is cut to 22 m so the target comes into
# view part-way along the Transit rather than at its start; the end is the camera-detected position, since the
# thesis's run is the partial mission from Launch to Camera Tracking.
# The run ends as Camera Tracking arrives, within Transit's 1 m arrival tolerance (thesis 5.2.1) of the camera's
# fused estimate, so the final error is about 1 m by construction (0.90 m with this seed; 0.97-1.01 m with seeds
# 1-3): final_position_error_m allows 1.25 m, which still tells the camera-detected position apart from the
# sonar-detected (8.6 m off in table 7.6) and the estimated (18 m off) ones.
name: thesis_7_3_1_tracking
seed: 731
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036910, east: 570138, depth: 15}
  target: {north: 7036910, east: 570138, depth: 15}
  end: {north: 7036900, east: 570152, depth: 15}
  operations: []
world:
  seabed_depth: 40
  target: {north: 7036900, east: 570152, depth: 15}
sensors:
  sonar: {range_m: 22, min_range_m: 1, fov_deg: 120, rate_hz: 1, noise_m: 0.3, noise_per_m: 0.03}
  camera: {range_m: 4, min_range_m: 0.3, fov_deg: 70, rate_hz: 2, noise_m: 0.05, noise_per_m: 0.01}
limits: {sim_time_s: 600}
expect:
  completed: true
  end_state: completed
  actions_include: [Launch, Descent, Transit, SonarTracking, CameraTracking]
  replans_include: [target_moved, target_moved]
  final_position_error_m: {le: 1.25}
  collisions: 0
  max_speed_mps: {le: 0.4}
