# Several targets (issue 15): two rovers, each a MAVLink system of its own (200 and 201),
# each tracked by its own ring of three in balanced cyclic pursuit (15).
# Ring A (1, 2, 3) circles rover A on 100 m orbits at 20 m/s; ring B (4, 5, 6) circles
# rover B on 120 m orbits at 24 m/s (V/rho = 0.2 rad/s for all six, eq. (10)). If B stops
# reporting for 10 s (`on_lost: join`), ring B joins A on its own 120 m orbits: two
# concentric rings about A, each at its own altitudes. Fly B's loss offline with
# `mavformation simulate missions/beyond/two-targets.yaml --outage 201@150-400`.
name: two-targets
duration_s: 400
step_s: 0.05
window_s: 40
orbit_rate_rps: 0.2
gains: {k1: 0.1, k2: 0.5}
telemetry: {position_hz: 4, attitude_hz: 4, airspeed_hz: 1, setpoint_hz: 4}
vehicles:
  - {id: 1, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, altitude_m: 120, start: {x_m: 0, y_m: 250, heading_deg: 90}}
  - {id: 2, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, altitude_m: 130, start: {x_m: 220, y_m: -120, heading_deg: 210}}
  - {id: 3, orbit_m: 100, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, altitude_m: 140, start: {x_m: -220, y_m: -120, heading_deg: 330}}
  - {id: 4, orbit_m: 120, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, altitude_m: 160, start: {x_m: 800, y_m: 300, heading_deg: 90}}
  - {id: 5, orbit_m: 120, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, altitude_m: 170, start: {x_m: 1060, y_m: -150, heading_deg: 210}}
  - {id: 6, orbit_m: 120, roll_limit_deg: 45, airframe: {roll_tau_s: 0.25, trim_throttle_pct: 50, turn_efficiency: 0.69, eas2tas: 1.07}, altitude_m: 180, start: {x_m: 540, y_m: -150, heading_deg: 330}}
targets:
  - name: A
    sysid: 200
    motion:
      - {duration_s: 400, speed_mps: 1.5, heading_deg: 60}
    measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
    accel_noise_mps2: 0.1
  - name: B
    sysid: 201
    start: {x_m: 800, y_m: 0}
    motion:
      - {duration_s: 400, speed_mps: 1.5, heading_deg: 300}
    measurement: {rate_hz: 5, noise_m: 1.0, dropout: 0.05}
    accel_noise_mps2: 0.1
    on_lost: join          # or loiter: ring B circles B's last estimate, held still
formation:
  engage_within_m: 10
  layers:
    - {name: ringA, law: cyclic, members: [1, 2, 3], kappa: 0.1, target: A}
    - {name: ringB, law: cyclic, members: [4, 5, 6], kappa: 0.1, target: B}
avoidance: {enabled: true, d_min_m: 15, vertical_separation_m: 15}   # two bands: ring A 120-140 m, ring B 160-180 m
tolerances: {range_m: 6.0, angle_deg: 13.0, distance_m: 10.0}   # gaps live within 13 deg: the rovers' ripple (trap 5), worst 11.9 over noise seeds 0-19, 0.0 with still rovers; means within 3.3
