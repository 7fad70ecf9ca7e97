# Fig. 8(c), balanced-triangle: leaders balanced (13), subgroups in triangles.
# Section 4, second example: {1,3,4,6,7,9} on the 15 m orbit at 30 m/s, {2,5,8} on the
# 19 m orbit at 38 m/s; subgroups {1,2,3}, {4,5,6}, {7,8,9} led by 1, 4 and 7 under
# law (16) with virtual agents. d_s = 10 m is chosen here (the paper gives none): each
# subgroup is a triangle with two 10 m sides (31.5 deg apart at the target).
# Random starts (spawn seed 1). Chosen here: target 2 m/s towards 060 deg, 120 s.
# Over MAVLink (`run --sitl`) these vehicles need an airframe that can hold 81 deg of bank:
# a 0.02 s roll lag, rolls at up to 720 deg/s, a 100 Hz main loop (SCHED_LOOP_RATE), thrust
# to spare (trim throttle 8 %: 84 deg on the 25 m orbit), telemetry at 100 Hz.
name: fig8c-balanced-triangle
telemetry_hz: 75       # 100 Hz main loop: ArduPlane refuses intervals under 1.25 loop periods
duration_s: 120
step_s: 0.01
window_s: 10
gains: {k1: 1.0, k2: 5.0}
spawn: {seed: 1, min_range_m: 20, max_range_m: 60}
vehicles:
  - {id: 1, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 2, orbit_m: 19, airspeed_mps: 38, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 3, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 4, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 5, orbit_m: 19, airspeed_mps: 38, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 6, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 7, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 8, orbit_m: 19, airspeed_mps: 38, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 9, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
target:
  start: {x_m: 0, y_m: 0}
  motion:
    - {duration_s: 120, speed_mps: 2.0, heading_deg: 60}
  measurement: {rate_hz: 10, noise_m: 0.3, dropout: 0.02}
  accel_noise_mps2: 0.1   # the target keeps a constant velocity: a smooth estimate
formation:
  layers:
    - {name: leaders, law: all_to_all, members: [1, 4, 7]}
    - {name: group1, law: chain_distance, members: [1, 2, 3], separation_m: 10, kv: 1.0, cv: 2.0}
    - {name: group2, law: chain_distance, members: [4, 5, 6], separation_m: 10, kv: 1.0, cv: 2.0}
    - {name: group3, law: chain_distance, members: [7, 8, 9], separation_m: 10, kv: 1.0, cv: 2.0}
# Tolerances are the moving-target bounds measured over 20 seeds (README); with a
# still target the same runs settle within 0.1 m and 0.5 deg.
tolerances: {range_m: 1.5, angle_deg: 16.0, distance_m: 2.0}   # live: gaps within 16 deg, sides within 2 m: the ripple (trap 5), worst 14.9 deg, 1.79 m over random starts 0-19
