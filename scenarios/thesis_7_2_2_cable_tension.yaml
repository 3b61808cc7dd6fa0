# Thesis section 7.2.2 (figs 7.4, 7.5): cable tension during Sonar Tracking.
# The thesis's numbers and behaviour: the tension alarm comes at about 160 s while the vehicle is sonar
# tracking; the reactive layer keeps station 5 s to confirm it, backtracks over the breadcrumbs (one every
# 10 s, the last 10) to where the vehicle was 100 s earlier, then hands over to manual control.
# Chosen here (the thesis gives no positions for this run): the target of section 7.3.1 (table 7.6: the
# estimate (7036910, 570138, 15) as mission.target, the camera-detected position as world.target, see
# thesis_7_3_1_tracking.yaml) with a start 20 m further south-west, (7036872, 570118, 10), so the Transit is long
# enough for Sonar Tracking to be under way at 160 s and not yet over; the sonar's range is 22 m as in 7.3.1.
# The snag (the thesis pressed a 'Cable Tension' button) adds the default 1200 N for 600 s, well past the
# 5 s confirmation, so the alarm is real; the end is the camera-detected position, never reached.
# final_position_near is where this run's vehicle was at t = 60 s, 100 s before the alarm, on its first Transit
# (the oldest of the 10 breadcrumbs is at most 100 s old); backtracking runs at the reactive 0.1 m/s, hence the
# ~300 s of CableTension.
name: thesis_7_2_2_cable_tension
seed: 722
vehicle: {start: {north: 7036872, east: 570118, depth: 10, heading: 0}}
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
events:
  - {at_s: 160, event: cable_snag, duration_s: 600}
limits: {sim_time_s: 600}
expect:
  completed: false
  end_state: manual_control
  actions_include: [Launch, Descent, Transit, SonarTracking, CableTension]
  replans_include: [target_moved]
  final_position_near: {north: 7036876.9, east: 570120.6, depth: 15, within_m: 1.5}
  collisions: 0
  max_speed_mps: {le: 0.4}
