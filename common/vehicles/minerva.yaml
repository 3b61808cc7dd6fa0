# ROV Minerva (Sperre SUB-fighter 7500, NTNU AUR-Lab), the thesis vehicle.
# Numbers: ../shared/reference/vehicle-parameters.md (S. M. Mo, NTNU 2015). Order of 6-vectors:
# surge, sway, heave, roll, pitch, yaw. Body frame x forward, y starboard, z down.
name: minerva
mass_kg: 460.0
inertia: [105.26, 104.02, 50.31]
added_mass: [293.0, 302.0, 326.0, 52.0, 52.0, 57.0]
linear_damping: [29.0, 41.0, 254.0, 34.0, 59.0, 45.0]
quadratic_damping: [292.0, 584.0, 635.0, 84.0, 148.0, 100.0]
# The published 0.49 m^3 displaced volume gives ~410 N of buoyancy, far more than a trimmed working
# ROV carries; we ship a near-neutral default (positive = floats up). A scenario may override it.
net_buoyancy_n: 5.0
# Radius of a sphere enclosing the hull, for contact with obstacles and the seabed (1.44 x 0.82 x 0.8 m
# frame, roughly): an assumption, not a published number.
hull_radius_m: 0.8
# Centres of gravity and buoyancy in the body frame, m (vehicle-parameters.md): 0.27 m of metacentric
# height keeps roll and pitch passively stable, which is why Njord controls only four DOF.
cog_m: [0.0, 0.0, 0.15]
cob_m: [0.0, 0.0, -0.12]
thrusters:
  names: [lateral, vertical_starboard, vertical_port, forward_starboard, forward_port]
  # Configuration matrix rows: surge, sway, heave, roll, pitch, yaw; columns: thrusters 1..5.
  configuration:
    - [0.0, 0.0, 0.0, 0.985, 0.985]
    - [1.0, 0.0, 0.0, -0.174, 0.174]
    - [0.0, 1.0, 1.0, 0.0, 0.0]
    - [0.0, 0.20, -0.20, 0.0, 0.0]
    - [0.0, 0.0, 0.0, 0.0, 0.0]
    - [0.166, 0.0, 0.0, 0.335, -0.335]
  diameter_m: [0.19, 0.22, 0.22, 0.22, 0.22]
  # Thrust T = k(sign n) * K_T(J) / K_T(0) * |n| n, n in rev/s, J = V_a / (n D) the advance ratio along
  # the thruster's axis. Two sets of numbers in vehicle-parameters.md disagree: rho D^4 theta K_T(0)
  # with its polynomials and loss factors gives 0.69 (lateral, vertical) and 0.86 (forward) N/(rev/s)^2,
  # about twice the J = 0 coefficients it also states (0.33, 0.42), and 0.03 in reverse where it states
  # 0.19. We keep the stated bollard coefficients below: they are the ones quoted for Minerva as
  # effective values, their reverse/forward ratio (0.19/0.42) is a believable ducted-propeller asymmetry
  # where 0.03/0.86 is not, and Njord's allocation inverts exactly these k_forward / k_reverse, so the
  # controller and the plant agree at J = 0. The K_T polynomials are used only for their shape, the
  # thrust loss with advance ratio (forward and reverse differ), normalised to 1 at J = 0.
  k_forward: [0.33, 0.33, 0.33, 0.42, 0.42]
  k_reverse: [0.33, 0.33, 0.33, 0.19, 0.19]
  kt_forward: [0.5, -0.66, -0.25, 0.24]
  kt_reverse: [0.025, -0.28, 0.17, 0.15]
  # Not in the reference: an assumed maximum shaft speed (about 260 N forward per horizontal thruster).
  max_rpm: [1500.0, 1500.0, 1500.0, 1500.0, 1500.0]
  # First-order spin-up time constant of the shaft speed, s (assumed).
  time_constant_s: 0.2
  # Electrical power per thruster at max_rpm (assumed); power scales with |rpm|^3 below it.
  max_power_w: [1000.0, 1500.0, 1500.0, 1500.0, 1500.0]
  # Command channels. Minerva's logs record four (side, vertical, starboard, port): the two vertical
  # thrusters share one. Verdandi accepts a command with one rpm per channel (4) or per thruster (5);
  # Njord sends five, and its allocation gives the vertical pair the same rpm anyway (no roll row in
  # the four controlled DOF), so both forms drive the same vehicle.
  channels: [[0], [1, 2], [3], [4]]
# A battery is not part of the tethered Minerva; this one (assumed numbers) lets the thesis's Charging
# operation and low-battery replanning be exercised.
battery:
  capacity_wh: 3000.0
  hotel_load_w: 250.0
  charge_power_w: 1500.0
# Njord's tuning (common/vehicle.py ControlParams). Reference model: third-order low-pass per DOF
# (north, east, depth, heading), speed-limited by the setpoint (0.3 m/s deliberative, 0.1 reactive).
# PID by pole placement on the total mass (surge, sway, heave, yaw): Kp = M w^2, Kd = 2 z w M,
# Ki = Kp w ki_ratio. Chosen by bench/tracking.py and the closed-loop tests, not taken from the thesis.
control:
  reference_omega: [0.25, 0.25, 0.3, 0.4]
  reference_zeta: [1.0, 1.0, 1.0, 1.0]
  max_yaw_rate_deg_s: 8.0
  max_accel_mps2: 0.05
  pid_omega: [0.35, 0.35, 0.4, 0.5]
  pid_zeta: 1.0
  ki_ratio: 0.1
  integral_authority: 0.3
  # Turn to the course before moving off (thesis 8.3): off by default so Frigg's setpoints are followed
  # as given; bench/tracking.py measures both (python -m services.njord_control --turn-first on).
  turn_first: false
  turn_first_tol_deg: 10.0
