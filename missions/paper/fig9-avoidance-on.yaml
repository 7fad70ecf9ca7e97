# Fig. 9 of the paper, second row: uniform spacing with collision avoidance summed as
# in (19). n = 5 on one 15 m orbit at 30 m/s, d_s = 10 m by law (6), d_min = 7 m,
# |u_a| <= 3 rad/s, piecewise-constant target velocity (legs below).
# Chosen here (the paper gives none): starts near the orbit with 3 (inside) and 4
# (outside) converging side by side, as in the paper's figure; K_r = 2, acting on
# neighbours closer than detect_m = 8 m (between d_min and d_s).
# variant: orbit is eq. (18) (sign flipped for compass headings, docs/conventions.md)
# plus an along-track part; `variant: paper` is (18) alone. Measured (README), closest
# approach over noise seeds 0-7: none 1.0-6.7 m, paper 5.3-7.0 m, orbit 6.1-7.8 m.
# Over MAVLink (`run --sitl`) these vehicles need an airframe that can hold 81 deg of bank:
# a 0.02 s roll lag, rolls at up to 720 deg/s, a 100 Hz main loop (SCHED_LOOP_RATE), thrust
# to spare (trim throttle 12 %), telemetry at 100 Hz.
name: fig9-avoidance-on
telemetry_hz: 75       # 100 Hz main loop: ArduPlane refuses intervals under 1.25 loop periods
duration_s: 90
step_s: 0.01
window_s: 10
gains: {k1: 1.0, k2: 5.0}
vehicles:
  - {id: 1, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: 13.9, y_m: 8.0, heading_deg: 150}}
  - {id: 2, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: 5.5, y_m: 15.0, heading_deg: 110}}
  - {id: 3, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: -5.5, y_m: 9.5, heading_deg: 60}}
  - {id: 4, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: -13.8, y_m: 19.7, heading_deg: 55}}
  - {id: 5, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 12}, start: {x_m: -15.8, y_m: -2.8, heading_deg: 350}}
target:
  start: {x_m: 0, y_m: 0}
  motion:
    - {duration_s: 30, speed_mps: 2.5, heading_deg: 90}
    - {duration_s: 30, speed_mps: 3.0, heading_deg: 0}
    - {duration_s: 30, speed_mps: 2.0, heading_deg: 225}
  measurement: {rate_hz: 10, noise_m: 0.3, dropout: 0.02}
  accel_noise_mps2: 0.5
formation:
  layers:
    - {name: chain, law: chain_distance, members: [1, 2, 3, 4, 5], order: listed, separation_m: 10, kv: 1.0, cv: 2.0}
avoidance: {enabled: true, variant: orbit, d_min_m: 7, detect_m: 8, gain: 2.0, max_rps: 3.0}
tolerances: {range_m: 1.5, angle_deg: 6.0, distance_m: 4.0}   # distances live within 4 m: worst 3.73 over noise seeds 0-19 (1.42 with exact reports: trap 5, the rest the noisy estimate)
