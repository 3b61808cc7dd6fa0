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
  # Bollard (J = 0) thrust coefficients T = k |n| n, n in rev/s, as vehicle-parameters.md states them
  # (about 0.33 lateral and vertical, 0.42 forward and 0.19 reverse on the horizontal pair).
  k_forward: [0.33, 0.33, 0.33, 0.42, 0.42]
  k_reverse: [0.33, 0.33, 0.33, 0.19, 0.19]
  # Not in the reference: an assumed maximum shaft speed (about 260 N forward per horizontal thruster).
  max_rpm: [1500.0, 1500.0, 1500.0, 1500.0, 1500.0]
  # First-order spin-up time constant of the shaft speed, s (assumed).
  time_constant_s: 0.2
