# The paper's Fig. 6 (uniform spacing by angle, law (17), virtual agents (11)-(12) across
# two orbits) scaled to ArduPilot SITL's `plane` model: orbits of 15 and 18 m become 100
# and 120 m, speeds 30 and 36 m/s become 20 and 24 m/s, so every orbit rate is 0.2 rad/s
# (eq. (10)) and k1, k2 are the paper's divided by ten. phi_s = 2 asin(10/30) as in the
# paper: 38.94 deg between neighbours; kappa 0.4: from the SITL loiters the chain settles at
# 158 s offline, where at 0.15 (the paper law's) it was still 8.5 deg wide at 300 s (2026-12-24). The airframe is the measured `plane` (turn
# efficiency 0.69: 24 m/s at 0.2 rad/s takes 35 deg of bank; roll limit 50).
# Flown by the standoff law (laws/standoff.py), as cyclic-three is: heading and airspeed inside
# a band of true airspeed [13, 31] m/s, the airspeed command led by 0.6 s; at the radio
# default for it (position 4 Hz, attitude 2, airspeed 6, setpoints 4, WIND 1: docs/radio.md).
name: fig6-two-orbits-arduplane
duration_s: 300
step_s: 0.05
window_s: 40
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
# phase_trim_s: the phase loop's integral. Each ArduPlane flies 0.1-0.8 % off its commanded
# true airspeed (its EAS2TAS grows with its altitude); without it the chain sat 40.6, 41.3,
# 42.5 deg on four ArduPlane SITL, with it 39.1, 38.9, 39.1 (2026-12-24, docs/wind.md)
tracking: {law: standoff, airspeed_tau_s: 0.6, phase_trim_s: 30}
airspeed_band_mps: [13, 31]   # true; inside the shim's and ArduPlane's indicated limits at eas2tas 1.07
# vehicles 3 and 4 cruise at 24 m/s: the shim's AIRSPEED_MIN for them is 0.6 x 24 = 14.4 indicated (15.4 true)
vehicles:
  - {id: 1, orbit_m: 100, roll_limit_deg: 50, altitude_m: 120, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, start: {x_m: -200, y_m: -150, heading_deg: 0}}
  - {id: 2, orbit_m: 100, roll_limit_deg: 50, altitude_m: 135, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, start: {x_m: -230, y_m: 30, heading_deg: 30}}
  - {id: 3, orbit_m: 120, roll_limit_deg: 50, airspeed_band_mps: [15.6, 31], altitude_m: 150, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, start: {x_m: -130, y_m: 200, heading_deg: 90}}
  - {id: 4, orbit_m: 120, roll_limit_deg: 50, airspeed_band_mps: [15.6, 31], altitude_m: 165, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, start: {x_m: 70, y_m: 260, heading_deg: 120}}
target:
  motion:
    - {duration_s: 300, speed_mps: 1.5, heading_deg: 45}
  measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
  accel_noise_mps2: 0.1
formation:
  engage_within_m: 10
  layers:
    - name: chain
      law: chain_angle
      members: [4, 3, 2, 1]
      order: listed
      separation_deg: 38.9424
      kappa: 0.4
      virtual_agents: true
tolerances: {range_m: 6.0, angle_deg: 8.0, distance_m: 15.0}
