# Issue 13, "the router restarts": `rov run`'s embedded router is SIGKILLed mid-transit and started again
# on the same endpoint 2 s (wall) later. Every client reconnects by itself; in lockstep (what `rov check`
# runs) Verdandi re-sends the step in flight and the run resumes where it was. What was published while
# the router was down is lost (the recording says so: recording.router_down), and so is every alarm a
# service raised meanwhile: no alarm of the outage reaches the monitor, so max_position_excursion_m (which
# measures until the fault's alarms clear, else 30 s of the mission) says nothing here and is not expected.
# In lockstep the vehicle cannot move while the step is stalled; the mission must complete.
name: fault_router_restart
seed: 6
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036902, east: 570125, depth: 15}
  end: {north: 7036932, east: 570112, depth: 0}
  operations: []
world:
  seabed_depth: 40
  obstacles: []
events:
  - {at_s: 55, event: router_restart, down_s: 2.0}
faults:
  peer_grace_s: 60
limits: {sim_time_s: 1200}
expect:
  completed: true
  end_state: completed
  collisions: 0
  final_position_error_m: {le: 1.0}
  actions_include: [Launch, Descent, Transit, Operation, Transit, Descent]
