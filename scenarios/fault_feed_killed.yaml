# Issue 13, "the obstacle feed dies": the VSLAM feed is SIGKILLed mid-transit towards an obstacle and
# restarted by `rov run`'s restart policy (no restart_after_s: on-failure, after the policy's backoff).
# Lockstep (what `rov check` runs): the simulation waits for the dead peer, so vehicle time stands still and
# Frigg's feed timeout (vehicle time) cannot run out; the loss shows as peer_lost/vslam from liveliness. The
# real-time promise (Frigg keeps station with feed_lost until the feed returns) is in bench/faults.py and
# the Frigg tests. The obstacle must still be seen and avoided once the feed is back.
name: fault_feed_killed
seed: 3
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036912, east: 570128, depth: 10}
  end: {north: 7036912, east: 570128, depth: 5}
  operations: []
world:
  seabed_depth: 40
  obstacles:
    - {id: 1, north: 7036904, east: 570128.5, depth: 10, diameter: 2}
events:
  - {at_s: 20, event: kill_service, service: vslam}  # the restart policy brings it back
faults:
  peer_grace_s: 60
limits: {sim_time_s: 900}
expect:
  completed: true
  collisions: 0
  min_clearance_m: {gt: 0.3}
  obstacles_detected: [1]
  faults_detected: [peer_lost/vslam]
