# BlueROV2 Heavy (Blue Robotics), a small 8-thruster vehicle: a second vehicle shows that vehicles are
# data, not code. Numbers: ../shared/reference/vehicle-parameters.md (von Benzon et al. 2022, table A1).
# Order of 6-vectors: surge, sway, heave, roll, pitch, yaw. Body frame x forward, y starboard, z down.
name: bluerov2_heavy
mass_kg: 13.5
inertia: [0.26, 0.23, 0.37]
added_mass: [6.36, 7.12, 18.68, 0.189, 0.135, 0.222]
linear_damping: [13.7, 0.0, 33.0, 0.0, 0.8, 0.0]
quadratic_damping: [141.0, 217.0, 190.0, 1.19, 0.47, 1.5]
# 0.0134 m^3 at rho 1000 (the table's tank water) is 131.45 N of buoyancy against 132.44 N of weight.
net_buoyancy_n: -0.99
hull_radius_m: 0.35
# The table gives the centre of buoyancy (z = -0.01 m) only; the centre of gravity 2 cm below the origin
# is an assumption (ballast), without which the thrusters' 8.5 cm lever would pitch the vehicle over.
cog_m: [0.0, 0.0, 0.02]
cob_m: [0.0, 0.0, -0.01]
thrusters:
  # 1-4 horizontal, vectored at 45 deg at (+-0.156, +-0.111, 0.085) m; 5-8 vertical at (+-0.12, +-0.218, 0) m.
  names: [h_front_starboard, h_front_port, h_aft_starboard, h_aft_port, v_front_starboard, v_front_port,
          v_aft_starboard, v_aft_port]
  # Columns: f = direction d_i, moment = r_i x d_i.
  configuration:
    - [0.707, 0.707, 0.707, 0.707, 0.0, 0.0, 0.0, 0.0]
    - [-0.707, 0.707, 0.707, -0.707, 0.0, 0.0, 0.0, 0.0]
    - [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
    - [0.060, -0.060, -0.060, 0.060, 0.218, -0.218, 0.218, -0.218]
    - [0.060, 0.060, 0.060, 0.060, -0.12, -0.12, 0.12, 0.12]
    - [-0.189, 0.189, -0.189, 0.189, 0.0, 0.0, 0.0, 0.0]
  diameter_m: [0.076, 0.076, 0.076, 0.076, 0.076, 0.076, 0.076, 0.076]
  # The T200's force(V) polynomial has odd powers only, so it is symmetric: about 30 N at full input
  # either way. With an assumed 3500 rpm at full input, k = 30 / (3500/60)^2.
  k_forward: [0.0088, 0.0088, 0.0088, 0.0088, 0.0088, 0.0088, 0.0088, 0.0088]
  k_reverse: [0.0088, 0.0088, 0.0088, 0.0088, 0.0088, 0.0088, 0.0088, 0.0088]
  max_rpm: [3500.0, 3500.0, 3500.0, 3500.0, 3500.0, 3500.0, 3500.0, 3500.0]
  time_constant_s: 0.1
  # Blue Robotics rates the T200 at about 350 W at 16 V full throttle (assumed here per thruster).
  max_power_w: [350.0, 350.0, 350.0, 350.0, 350.0, 350.0, 350.0, 350.0]
battery:
  capacity_wh: 266.0  # 18 Ah at 14.8 V
  hotel_load_w: 20.0
  charge_power_w: 200.0
# Njord's tuning (common/vehicle.py ControlParams): stiffer than Minerva's because the vehicle is light
# (about 20-32 kg with added mass). Pitch is not controlled (four DOF) and this vehicle pitches
# noticeably in transit, so depth holding is looser than on Minerva.
control:
  pid_omega: [0.6, 0.6, 1.0, 1.0]
