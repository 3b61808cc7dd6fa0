# OCEANS'20 paper section III-C2 (figs 12, 13, table IV): the full mission with obstacle avoidance,
# Launch-Descent-Transit-Mapping (OA and Charging)-Sampling (OA)-Transit (OA)-Descent, with the obstacles of
# table IV (obstacle 2 at 16 m depth, obstacle 3 at east 570112). The rest as thesis_7_4_1_full_mission, whose
# choices (dock, low-battery point, end position, charge level) it shares.
name: paper_III_C2_full_mission
seed: 332
vehicle:
  start: {north: 7036892, east: 570128, depth: 10, heading: 0}
  # Battery numbers are assumptions (Minerva is tethered): small enough that Charging takes minutes.
  battery: {initial_soc: 0.8, low_threshold: 0.2, capacity_wh: 200}
mission:
  operation_site: {north: 7036912, east: 570143, depth: 15}
  end: {north: 7036880, east: 570108, depth: 5}
  # 0.8 (assumed): the rest of the mission after Charging uses ~90 Wh, so the battery does not go low again.
  charge_until_soc: 0.8
  operations:
    - mapping:
        waypoints:
          - [7036912, 570143, 15]
          - [7036887, 570143, 15]
          - [7036887, 570138, 15]
          - [7036912, 570138, 15]
          - [7036912, 570133, 15]
          - [7036887, 570133, 15]
    - sampling: {center: [7036920, 570112, 15], radius: 5}
world:
  seabed_depth: 28
  dock: {north: 7036875, east: 570135, depth: 27, heading: 0}
  obstacles:
    - {id: 1, north: 7036900, east: 570144, depth: 15, diameter: 2}
    - {id: 2, north: 7036907, east: 570122, depth: 16, diameter: 1}
    - {id: 3, north: 7036900, east: 570112, depth: 15, diameter: 1}
    - {id: 4, north: 7036893, east: 570105, depth: 15, diameter: 2}
events:
  - {when: {near: [7036887, 570143, 15], within_m: 1.5}, event: low_battery}
limits: {sim_time_s: 3000}
expect:
  completed: true
  end_state: completed
  obstacles_detected: [1, 2, 3, 4]
  collisions: 0
  min_clearance_m: {gt: 0.5}
  final_position_error_m: {le: 1.0}
  # the paper's sequence with its reactive stretches: obstacle 1 during Mapping, obstacles 3 then 4 during the
  # return Transit (table IV's obstacle 3 at east 570112 lies on that Transit's line, and avoiding it west leads
  # onto obstacle 4); actions as started, so an action resumed after a reactive stretch is not listed again
  actions_include:
    [Launch, Descent, Transit, Mapping, ObstacleAvoidance, Charging, Mapping, Sampling, Transit, ObstacleAvoidance,
     ObstacleAvoidance, Descent]
  replans_include: [low_battery, charged, obstacle_on_path]
