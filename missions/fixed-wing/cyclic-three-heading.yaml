# The heading profile (MAV_CMD_GUIDED_CHANGE_HEADING): three aeroplanes in balanced cyclic pursuit (15) around a slow rover: 20 m/s on
# 100 m orbits (0.2 rad/s, 22 deg of bank; roll limit 35 deg). The paper's gains
# are scaled to the orbit rate, as docs/conventions.md records (0.2 rad/s: k1, k2,
# kappa divided by ten). Starts: loitering 250 m from the target.
name: cyclic-three-heading
duration_s: 240
step_s: 0.05
telemetry_hz: 20   # streams and setpoints at the control rate, as flown since written (about 2.5 kB/s a vehicle; the radio default is 4 Hz: docs/radio.md)
window_s: 40
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
vehicles:
  - {id: 1, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, profile: heading, altitude_m: 120, start: {x_m: 0, y_m: 250, heading_deg: 90}}
  - {id: 2, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, profile: heading, altitude_m: 130, start: {x_m: 220, y_m: -120, heading_deg: 210}}
  - {id: 3, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, profile: heading, altitude_m: 140, start: {x_m: -220, y_m: -120, heading_deg: 330}}
target:
  motion:
    - {duration_s: 240, speed_mps: 1.5, heading_deg: 60}
  measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
  accel_noise_mps2: 0.1
formation:
  engage_within_m: 10
  layers:
    - {name: ring, law: cyclic, members: [1, 2, 3], kappa: 0.1}
# Over MAVLink (0.2 s bank lag, telemetry at 20 Hz) the range error peaks near 5.5 m.
# judged live (the worst tick): the paper law at a fixed airspeed ripples 10.1-11.8 deg here
# over noise seeds 0-19 (simulate), around a target at walking pace (docs/report.md)
tolerances: {range_m: 6.0, angle_deg: 13.0, distance_m: 10.0}
