# Fig. 9 of the paper with the safety filter (docs/separation.md): the fig9-avoidance-on
# mission (eq. (18), sign flipped for compass headings, plus the along-track `orbit` part)
# with a yaw-rate filter applied last to the sum (19): for every pair closer than 21 m
# (3 d_min) a second-order barrier on h = d^2 - d_min^2, h'' + 2a h' + a^2 h >= 0 with
# a = 10 /s, the nominal yaw rates projected onto those rows within each vehicle's
# g tan(85 deg) / 30 = 3.74 rad/s. Measured, closest approach over noise seeds 0-19:
# 7.03-7.76 m, 20 of 20 at or above d_min = 7 m (fig9-avoidance-on: 4.32-7.76 m, 16 of 20);
# the formation reached in 18 of 20, the same two seeds (6, 11) as without avoidance.
# Over MAVLink (`run --sitl`) these vehicles need an airframe that can hold 81 deg of bank:
# a 0.02 s roll lag, rolls at up to 720 deg/s, a 100 Hz main loop (SCHED_LOOP_RATE), thrust
# to spare (trim throttle 12 %), telemetry at 100 Hz.
name: fig9-avoidance-safety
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
avoidance: {enabled: true, variant: orbit, d_min_m: 7, detect_m: 8, gain: 2.0, max_rps: 3.0, filter: safety}
tolerances: {range_m: 1.5, angle_deg: 6.0, distance_m: 4.0}   # distances live within 4 m: worst 3.57 over noise seeds 0-19 (1.42 with exact reports: trap 5, the rest the noisy estimate)
