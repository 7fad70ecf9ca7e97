# Formation pattern switching over MAVLink (issue 15): cyclic-three's aeroplanes and rover
# fly three phases in one mission.
# 1. ring: balanced cyclic pursuit (15), 120 deg apart.
# 2. arc: once the ring has held its tolerances for 30 s (or 150 s after it began), a
#    chain by separation angle (7)/(17), phase variant: 2 keeps 40 deg behind 1, 3 keeps
#    40 deg behind 2.
# 3. wide: at 300 s, the ring again on 120 m orbits (airspeeds stay: V/rho is 0.167 rad/s
#    for all three, eq. (10)).
# Each switch is blended over 8 s, so the bank commanded moves at most a few deg/s
# faster than the formation itself asks (docs/phases.md).
# Flown by the standoff law (laws/standoff.py), as cyclic-three is: heading and airspeed inside
# a band of true airspeed [13, 31] m/s, the airspeed command led by 0.6 s; at the radio
# default for it (position 4 Hz, attitude 2, airspeed 6, setpoints 4, WIND 1: docs/radio.md).
name: phases-three
duration_s: 480
step_s: 0.05
window_s: 40
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
tracking: {law: standoff, airspeed_tau_s: 0.6}
airspeed_band_mps: [13, 31]   # true; inside the shim's and ArduPlane's indicated limits at eas2tas 1.07
vehicles:
  - {id: 1, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 120, start: {x_m: 0, y_m: 250, heading_deg: 90}}
  - {id: 2, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 130, start: {x_m: 220, y_m: -120, heading_deg: 210}}
  - {id: 3, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 140, start: {x_m: -220, y_m: -120, heading_deg: 330}}
target:
  motion:
    - {duration_s: 480, speed_mps: 1.5, heading_deg: 60}
  measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
  accel_noise_mps2: 0.1
formation:
  engage_within_m: 10
phases:
  - name: ring
    transition_s: 8
    layers:
      - {name: ring, law: cyclic, members: [1, 2, 3], kappa: 0.1}
  - name: arc
    start: {settled_for_s: 30, timeout_s: 150}
    transition_s: 8
    layers:
      - {name: arc, law: chain_angle, members: [1, 2, 3], separation_deg: 40, variant: phase, kappa: 0.1}
  - name: wide
    start: {at_s: 300}
    transition_s: 8
    orbits_m: {1: 120, 2: 120, 3: 120}
    layers:
      - {name: ring, law: cyclic, members: [1, 2, 3], kappa: 0.1}
# judged live (the worst tick), each phase on its own window. The paper law at a fixed airspeed
# rippled 12.8-15.2 deg here (simulate, seeds 0-19). The standoff law on 3 ArduPlane SITL
# (2026-12-24): ring 15.8 deg, wide
# ring 1.8 deg; offline 5.9 and 0.7. The ring phase ends once it has held 30 s, so its window
# holds the settling
tolerances: {range_m: 6.0, angle_deg: 17.0, distance_m: 10.0}
