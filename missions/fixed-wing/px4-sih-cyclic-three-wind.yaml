# px4-sih-cyclic-three by the standoff law in wind (docs/wind.md): heading and airspeed in a
# band of [10.5, 17] m/s, which needs more thrust than SIH's default 6 N (the real-SITL test
# starts SIH with SIH_F_T_MAX 12). The rest as px4-sih-cyclic-three:
# Three PX4 SIH airplanes (PX4's built-in simulator, airframe 10041) in balanced cyclic
# pursuit (15), flown in OFFBOARD with attitude setpoints. The airframe as measured on its
# SITL: about 12 m/s at 80 % thrust (FW_AIRSPD_MIN 10, MAX 20; its 15 m/s trim is out of
# reach), FW_R_LIM 50, loiter radius 80 m. So: 80 m orbits at 12 m/s (0.15 rad/s), the
# paper's gains scaled to that rate (k1, k2, kappa x 0.075). Home is PX4's SITL default at
# 0 m AMSL; `python -m mavformation.realsitl.px4` puts instance i's home 300 m east of it
# and its loiter 15 m above the one before. The starts are for the shim; against SITL the
# vehicles start where they loiter.
name: px4-sih-cyclic-three-wind
duration_s: 240
step_s: 0.05
window_s: 40
orbit_rate_rps: 0.15
gains: {k1: 0.075, k2: 0.375}
# the airspeed led by 0.4 s (and simulate's lag): on 3 PX4 SIH in SIH_WIND_E -3, one run each,
# 2026-12-24: 0.8 s 10.1 deg live, 0.4 s 6.3 deg (docs/wind.md)
# and learned in flight from there (lead_learn_s, runtime/lead.py)
tracking: {law: standoff, airspeed_tau_s: 0.4, lead_learn_s: 30}
airspeed_band_mps: [10.5, 17]
wind: {east_mps: 3, north_mps: 0}   # SIH_WIND_E -3: SIH's parameter says where it comes from
telemetry: {position_hz: 10, attitude_hz: 10, airspeed_hz: 10, setpoint_hz: 10}
home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 0}
vehicles:
  - {id: 1, orbit_m: 80, roll_limit_deg: 45, altitude_m: 60, airframe: {autopilot: px4, roll_tau_s: 0.4, trim_throttle_pct: 60, airspeed_tau_s: 0.4},
     start: {x_m: 0, y_m: 80, heading_deg: 90}}
  - {id: 2, orbit_m: 80, roll_limit_deg: 45, altitude_m: 75, airframe: {autopilot: px4, roll_tau_s: 0.4, trim_throttle_pct: 60, airspeed_tau_s: 0.4},
     start: {x_m: 300, y_m: 80, heading_deg: 90}}
  - {id: 3, orbit_m: 80, roll_limit_deg: 45, altitude_m: 90, airframe: {autopilot: px4, roll_tau_s: 0.4, trim_throttle_pct: 60, airspeed_tau_s: 0.4},
     start: {x_m: 600, y_m: 80, heading_deg: 90}}
target:
  start: {x_m: 300, y_m: -150}
  motion:
    - {duration_s: 240, speed_mps: 1.0, heading_deg: 60}
  measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
  accel_noise_mps2: 0.1
  model: acceleration
formation:
  engage_within_m: 10
  engage_min_separation_m: 20
  layers:
    - {name: ring, law: cyclic, members: [1, 2, 3], kappa: 0.075}
# judged live (the worst tick): the paper law at a fixed airspeed ripples 11.4-13.3 deg here
# over noise seeds 0-19 (simulate), around a target at walking pace (docs/report.md)
tolerances: {range_m: 6.0, angle_deg: 15.0, distance_m: 10.0}
