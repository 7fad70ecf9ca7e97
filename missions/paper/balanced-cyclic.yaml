# Balanced circular formation, law (15): 5 vehicles on one 15 m orbit at 30 m/s, 72 deg apart.
# Random starts (spawn seed 3); with order: angular (the default) the pursuit order
# follows the vehicles' places around the target when the formation engages.
# Chosen here: target 2.5 m/s towards 300 deg, 10 Hz reports with 0.3 m noise, 90 s.
# Over MAVLink (`run --sitl`) these vehicles need an airframe that can hold 81 deg of bank:
# a 0.02 s roll lag, rolls at up to 720 deg/s, a 100 Hz main loop (SCHED_LOOP_RATE), thrust
# to spare (trim throttle 12 %), telemetry at 100 Hz.
name: balanced-cyclic
telemetry_hz: 75       # 100 Hz main loop: ArduPlane refuses intervals under 1.25 loop periods
duration_s: 90
step_s: 0.01
window_s: 10
gains: {k1: 1.0, k2: 5.0}
spawn: {seed: 3, min_range_m: 20, max_range_m: 60}
vehicles:
  - {id: 1, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}}
  - {id: 2, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}}
  - {id: 3, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}}
  - {id: 4, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}}
  - {id: 5, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}}
target:
  start: {x_m: 0, y_m: 0}
  motion:
    - {duration_s: 90, speed_mps: 2.5, heading_deg: 300}
  measurement: {rate_hz: 10, noise_m: 0.3, dropout: 0.02}
  accel_noise_mps2: 0.1   # the target keeps a constant velocity: a smooth estimate
formation:
  layers:
    - {name: all, law: cyclic, members: [1, 2, 3, 4, 5], kappa: 1.0}
# Moving-target bounds measured over 20 seeds (README); still, they settle within 0.1 m.
tolerances: {range_m: 2.0, angle_deg: 15.0, distance_m: 1.5}   # gaps live within 15 deg: the ripple (trap 5), worst 13.5 over random starts 0-19 (7, 16: 72 deg off in the mean too); means within 2.7
