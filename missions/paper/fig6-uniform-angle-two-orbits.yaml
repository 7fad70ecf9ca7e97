# Fig. 6 of the paper: uniform spacing by separation angle, law (17), on two orbits.
# Chain 1 -> 2 -> 3 -> 4 (1 seeks 2, 2 seeks 3, 3 seeks 4; 4 seeks no one): members
# are listed front to back, so the head, 4, comes first.
# phi_s = 2 asin(10 / 30) = 38.9424 deg, eq. (9) with d_s = 10 m on the 15 m orbit.
# Values the paper leaves open, chosen here: start poses, target speed and heading
# (2.8 m/s towards 045 deg), measurement 10 Hz with 0.3 m noise and 2 % dropouts.
# The paper's 2 rad/s orbits need about 81 deg of bank: these are kinematic vehicles
# (roll limit 85 deg), not aeroplanes; missions/fixed-wing/ has flyable ones.
# Over MAVLink (`run --sitl`) these vehicles need an airframe that can hold 81 deg of bank:
# a 0.02 s roll lag, rolls at up to 720 deg/s, a 100 Hz main loop (SCHED_LOOP_RATE), thrust
# to spare (trim throttle 12 %), telemetry at 100 Hz.
name: fig6-uniform-angle-two-orbits
telemetry_hz: 75       # 100 Hz main loop: ArduPlane refuses intervals under 1.25 loop periods
duration_s: 90
step_s: 0.01
window_s: 10
gains: {k1: 1.0, k2: 5.0}
vehicles:
  - {id: 1, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: -30, y_m: -20, heading_deg: 0}}
  - {id: 2, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: -35, y_m: 5, heading_deg: 30}}
  - {id: 3, orbit_m: 18, airspeed_mps: 36, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: -20, y_m: 30, heading_deg: 90}}
  - {id: 4, orbit_m: 18, airspeed_mps: 36, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: 10, y_m: 40, heading_deg: 120}}
target:
  start: {x_m: 0, y_m: 0}
  motion:
    - {duration_s: 90, speed_mps: 2.8, heading_deg: 45}
  measurement: {rate_hz: 10, noise_m: 0.3, dropout: 0.02}
  accel_noise_mps2: 0.1   # the target keeps a constant velocity: a smooth estimate
formation:
  layers:
    - name: chain
      law: chain_angle
      members: [4, 3, 2, 1]
      order: listed
      separation_deg: 38.9424
      kappa: 1.0
      virtual_agents: true
# Moving-target bounds (Proposition 1): about 0.6 m of range and +-5 deg ripple.
tolerances: {range_m: 1.0, angle_deg: 10.0, distance_m: 1.5}   # angles live within 10 deg: the ripple (trap 5), worst 9.0 over noise seeds 0-19 (5.5 with exact reports); means within 3.1
