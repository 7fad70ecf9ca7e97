# Four aeroplanes in balanced cyclic pursuit (15) around a slow rover, sized like
# cyclic-three (20 m/s on 100 m orbits, 22 deg of bank, roll limit 35 deg). With
# four the gaps are 90 deg; if one is lost the other three re-form at 120 deg
# (rehearse it with `mavformation run ... --sitl --link-loss 4@80`).
# Flown by the standoff law (laws/standoff.py), as cyclic-three is: heading and airspeed inside
# a band of true airspeed [13, 31] m/s, the airspeed command led by 0.6 s; at the radio
# default for it (position 4 Hz, attitude 2, airspeed 6, setpoints 4, WIND 1: docs/radio.md).
name: cyclic-four
duration_s: 300
step_s: 0.05
window_s: 40
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
tracking: {law: standoff, airspeed_tau_s: 0.6}
airspeed_band_mps: [13, 31]   # true; inside the shim's and ArduPlane's indicated limits at eas2tas 1.07
vehicles:
  - {id: 1, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 120, start: {x_m: 0, y_m: 250, heading_deg: 90}}
  - {id: 2, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 130, start: {x_m: 250, y_m: 0, heading_deg: 180}}
  - {id: 3, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 140, start: {x_m: 0, y_m: -250, heading_deg: 270}}
  - {id: 4, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 150, start: {x_m: -250, y_m: 0, heading_deg: 0}}
target:
  motion:
    - {duration_s: 300, speed_mps: 1.5, heading_deg: 60}
  measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
  accel_noise_mps2: 0.1
formation:
  engage_within_m: 10
  layers:
    - {name: ring, law: cyclic, members: [1, 2, 3, 4], kappa: 0.1}
# judged live (the worst tick). The paper law at a fixed airspeed rippled 7.9-9.9 deg here (its
# tolerance was 11); the standoff law: 0.7 deg offline, 2.2 deg on 4 ArduPlane SITL (2026-12-24)
tolerances: {range_m: 6.0, angle_deg: 8.0, distance_m: 10.0}
