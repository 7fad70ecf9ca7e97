# Fig. 9 of the paper, first row: the same mission WITHOUT collision avoidance, eq. (18)
# summed as in (19). n = 5 on one 15 m orbit at 30 m/s, d_s = 10 m by law (6),
# d_min = 7 m, |u_a| <= 3 rad/s, piecewise-constant target velocity.
# Chosen here (the paper gives none): K_r = 3, acting on neighbours closer than
# detect_m = d_min (the paper's N(r_i)); starts near the orbit with 3 (inside) and 4
# (outside) converging side by side, the encounter of the paper's Fig. 9; target legs below.
# Measured (README): closest approach 1.4-3.3 m without avoidance, 5.1-6.0 m with it,
# over noise seeds 0-3. (18) raises it but does not hold it at d_min: see README.
# The sign of (18) is flipped for compass headings: see CONVENTIONS.md, trap 1.
name: fig9-avoidance-off
duration_s: 90
step_s: 0.01
window_s: 10
gains: {k1: 1.0, k2: 5.0}
vehicles:
  - {id: 1, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, start: {x_m: 11.9, y_m: 10.7, heading_deg: 138}}
  - {id: 2, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, start: {x_m: 2.5, y_m: 15.8, heading_deg: 99}}
  - {id: 3, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, start: {x_m: -5.5, y_m: 9.5, heading_deg: 60}}
  - {id: 4, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, start: {x_m: -11.5, y_m: 16.4, heading_deg: 55}}
  - {id: 5, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 85, start: {x_m: -15.2, y_m: -4.9, heading_deg: 342}}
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
avoidance: {enabled: false, d_min_m: 7, detect_m: 7, gain: 3.0, max_rps: 3.0}
tolerances: {range_m: 1.5, angle_deg: 6.0, distance_m: 1.5}
