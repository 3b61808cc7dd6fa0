# Issue 13, "Njord dies": Njord (observer and control) is SIGKILLed mid-transit and `rov run` starts it
# again 1 s (wall) later. `rov check` runs lockstep (a scenario cannot ask for real time), so the
# simulation waits for the dead peer: Verdandi sees its liveliness token vanish, names it (peer_lost/njord),
# keeps re-sending the tick within faults.peer_grace_s, and the restarted Njord rejoins on it. The vehicle
# must not move away while Njord is gone (vehicle time stands still in lockstep; the ESC watchdog covers real
# time, see bench/faults.py) and the mission completes. The fault lands at the first tick the runner sees at
# or after at_s: under load that can be a step or two later, so the numbers below have margins.
name: fault_njord_killed
seed: 1
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036902, east: 570125, depth: 15}
  end: {north: 7036932, east: 570112, depth: 0}
  operations: []
world:
  seabed_depth: 40
  obstacles: []
events:
  - {at_s: 55, event: kill_service, service: njord, restart_after_s: 1.0}  # Transit runs ~38-75 s
faults:
  peer_grace_s: 60  # wall seconds: a Python service restarts in several seconds on a loaded machine
limits: {sim_time_s: 1200}
expect:
  completed: true
  end_state: completed
  collisions: 0
  final_position_error_m: {le: 1.0}
  faults_detected: [peer_lost/njord]
  max_position_excursion_m: {le: 1.0}
  actions_include: [Launch, Descent, Transit, Operation, Transit, Descent]
