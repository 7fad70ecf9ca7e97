# The paper's Fig. 6 (uniform spacing by angle, law (17), virtual agents (11)-(12) across
# two orbits) scaled to ArduPilot SITL's `plane` model: orbits of 15 and 18 m become 100
# and 120 m, speeds 30 and 36 m/s become 20 and 24 m/s, so every orbit rate is 0.2 rad/s
# (eq. (10)) and k1, k2 are the paper's divided by ten. phi_s = 2 asin(10/30) as in the
# paper: 38.94 deg between neighbours; kappa 0.15 (at 0.1 the chain was still closing at 300 s
# from the SITL loiters, offline too). The airframe is the measured `plane` (turn
# efficiency 0.69: 24 m/s at 0.2 rad/s takes 35 deg of bank; roll limit 50).
name: fig6-two-orbits-arduplane
duration_s: 300
step_s: 0.05
telemetry_hz: 20   # streams and setpoints at the control rate, as flown since written (about 2.5 kB/s a vehicle; the radio default is 4 Hz: docs/radio.md)
window_s: 40
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
vehicles:
  - {id: 1, orbit_m: 100, roll_limit_deg: 50, altitude_m: 120, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, start: {x_m: -200, y_m: -150, heading_deg: 0}}
  - {id: 2, orbit_m: 100, roll_limit_deg: 50, altitude_m: 135, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, start: {x_m: -230, y_m: 30, heading_deg: 30}}
  - {id: 3, orbit_m: 120, roll_limit_deg: 50, altitude_m: 150, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, start: {x_m: -130, y_m: 200, heading_deg: 90}}
  - {id: 4, orbit_m: 120, roll_limit_deg: 50, altitude_m: 165, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, start: {x_m: 70, y_m: 260, heading_deg: 120}}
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
      kappa: 0.15
      virtual_agents: true
tolerances: {range_m: 6.0, angle_deg: 8.0, distance_m: 15.0}
