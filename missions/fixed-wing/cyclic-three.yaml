# Three aeroplanes in balanced cyclic pursuit (15) around a slow rover: 20 m/s on
# 100 m orbits (0.2 rad/s). The airframe is ArduPilot SITL's `plane` model as measured:
# it turns at 0.69 of the coordinated rate, so the orbit takes about 31 deg of bank, not
# 22 (roll limit 45). The paper's gains are scaled to the orbit rate, as docs/conventions.md
# records (0.2 rad/s: k1, k2, kappa divided by ten). Starts: loitering 250 m from the target.
# Flown by the standoff law (laws/standoff.py): heading and airspeed inside a band of true
# airspeed [13, 31] m/s, wind and target motion fed forward, a target filter that follows
# turns, so it holds in wind and around a vehicle (docs/wind.md). Add `wind:` to fly in it.
name: cyclic-three
duration_s: 240
step_s: 0.05
window_s: 40
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
# airspeed_tau_s: how far the airspeed command leads (and simulate's airspeed lag). Flown on
# 3 ArduPlane SITL in 8 m/s (2026-12-24, one run each, live gaps): 1.6 s 13.4 deg, 0.8 s 6.97,
# 0.6 s 5.54, 0.5 s 5.11, 0.4 s 3.79. Offline a 10 m/s car that stops and starts holds its
# bar down to 0.6 s, not at 0.5 (docs/wind.md)
# lead_learn_s: over MAVLink each vehicle's lead is learned from its airspeed reports at this
# time constant (runtime/lead.py): over the shim in 8 m/s from eight directions, live gaps
# 2.86-3.65 deg learned against 3.30-4.55 at the fixed 0.6 s (2026-12-24, docs/wind.md)
tracking: {law: standoff, airspeed_tau_s: 0.6, lead_learn_s: 30}
airspeed_band_mps: [13, 31]   # true; 12.1..29 indicated at eas2tas 1.07: inside the shim's 12..30 and ArduPlane's 10..30
# one SiK radio for the team: under 500 B/s each way per vehicle (docs/radio.md). The
# airspeed is read most often: the thrust loop holds a moving airspeed command on it
# (over the shim in 8 m/s, 4 Hz airspeed gave 3.8 deg live gaps, 6 Hz 3.1)
telemetry: {position_hz: 4, attitude_hz: 2, airspeed_hz: 6, setpoint_hz: 4, wind_hz: 1}
vehicles:
  - {id: 1, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 120, start: {x_m: 0, y_m: 250, heading_deg: 90}}
  - {id: 2, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 130, start: {x_m: 220, y_m: -120, heading_deg: 210}}
  - {id: 3, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07, airspeed_tau_s: 0.6}, altitude_m: 140, start: {x_m: -220, y_m: -120, heading_deg: 330}}
target:
  motion:
    - {duration_s: 240, speed_mps: 1.5, heading_deg: 60}
  measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
  accel_noise_mps2: 0.1
  model: acceleration
formation:
  engage_within_m: 10
  layers:
    - {name: ring, law: cyclic, members: [1, 2, 3], kappa: 0.1}
# judged live (the worst tick). Over the shim in lock-step, still air: 4.7 m against the
# target's reports, 2.0 deg; in 8 m/s from the west 5.8 m, 3.1 deg (docs/wind.md)
tolerances: {range_m: 6.0, angle_deg: 8.0, distance_m: 10.0}
