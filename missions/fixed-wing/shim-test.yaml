# Three real-sized aeroplanes for the SITL shim's tests: 20 m/s, 35 deg roll limit,
# 200 m orbits (bank atan(V^2 / (g rho)) = 11.5 deg), the target at 5 Hz.
name: shim-test
duration_s: 120
telemetry_hz: 40   # streams at 40 Hz and setpoints at the control rate, as flown since written (the radio default is 4 Hz: docs/radio.md)
orbit_rate_rps: 0.1
vehicles:
  - {id: 1, orbit_m: 200, roll_limit_deg: 35, altitude_m: 120, start: {x_m: 0, y_m: 400, heading_deg: 90}}
  - {id: 2, orbit_m: 200, roll_limit_deg: 35, altitude_m: 120, start: {x_m: 400, y_m: 0, heading_deg: 180}}
  - {id: 3, orbit_m: 200, roll_limit_deg: 35, altitude_m: 120, start: {x_m: 0, y_m: -400, heading_deg: 270}}
target:
  motion:
    - {duration_s: 120, speed_mps: 3, heading_deg: 45}
  measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.0}
formation:
  layers:
    - {name: ring, law: cyclic, members: [1, 2, 3]}
