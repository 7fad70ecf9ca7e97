# cyclic-three with vehicle 3 on PX4: one controller flies ArduPlane in GUIDED and PX4
# in OFFBOARD side by side. Each vehicle's autopilot is read from its heartbeat; the
# shim is told which to emulate by `airframe.autopilot`. 20 m/s on 100 m orbits
# (0.2 rad/s, 22 deg of bank; roll limit 35 deg), gains scaled as in cyclic-three.
# Flown by the standoff law with the airspeed band, as cyclic-three is, at the radio default
# for it (PX4's own for vehicle 3: docs/radio.md).
name: cyclic-three-px4
duration_s: 240
step_s: 0.05
window_s: 40
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
tracking: {law: standoff, airspeed_tau_s: 0.6}
airspeed_band_mps: [13, 29]   # true; eas2tas 1 here, so inside the shim's 12..30 indicated
vehicles:
  - {id: 1, orbit_m: 100, roll_limit_deg: 35, altitude_m: 120, start: {x_m: 0, y_m: 250, heading_deg: 90}}
  - {id: 2, orbit_m: 100, roll_limit_deg: 35, altitude_m: 130, start: {x_m: 220, y_m: -120, heading_deg: 210}}
  - {id: 3, orbit_m: 100, roll_limit_deg: 35, altitude_m: 140, start: {x_m: -220, y_m: -120, heading_deg: 330},
     airframe: {autopilot: px4}}
target:
  motion:
    - {duration_s: 240, speed_mps: 1.5, heading_deg: 60}
  measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
  accel_noise_mps2: 0.1
formation:
  engage_within_m: 10
  layers:
    - {name: ring, law: cyclic, members: [1, 2, 3], kappa: 0.1}
# judged live (the worst tick). The paper law at a fixed airspeed rippled 10.1-11.8 deg here (its
# tolerance was 13); the standoff law: 3.1 deg offline, 1.3 deg over the shim in lock-step
tolerances: {range_m: 6.0, angle_deg: 8.0, distance_m: 10.0}
