# Issue 13, "Frigg restarts": Frigg (autonomy) is SIGKILLed during the Mapping operation and started again
# 1 s (wall) later with the same --state-dir. It reloads its journal, says so (event `resumed`), finishes the
# interrupted Mapping and never repeats a finished action: Launch, Descent and the first Transit are done
# once; Njord keeps station meanwhile (in lockstep the simulation also waits for the dead peer). Lockstep
# (what `rov check` runs).
name: fault_frigg_restart
seed: 2
vehicle: {start: {north: 7036892, east: 570128, depth: 10, heading: 0}}
mission:
  operation_site: {north: 7036898, east: 570128, depth: 12}
  end: {north: 7036892, east: 570128, depth: 5}
  operations:
    - mapping:
        waypoints:
          - [7036898, 570128, 12]
          - [7036904, 570128, 12]
          - [7036904, 570132, 12]
          - [7036898, 570132, 12]
world:
  seabed_depth: 30
  obstacles: []
events:
  - {at_s: 70, event: kill_service, service: frigg, restart_after_s: 1.0}  # Mapping runs ~50-120 s
faults:
  peer_grace_s: 60
limits: {sim_time_s: 900}
expect:
  completed: true
  end_state: completed
  collisions: 0
  final_position_error_m: {le: 1.0}
  faults_detected: [peer_lost/frigg]
  events_include: [frigg/resumed]
  actions_finished: {Launch: 1, Mapping: 1}
  actions_include: [Launch, Descent, Transit, Mapping, Transit, Descent]
