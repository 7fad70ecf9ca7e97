# Fig. 8(b), uniform-line: leaders uniformly spaced (7) 60 deg apart, subgroups in radial lines.
# Section 4, first example: {1,4,7}, {2,5,8}, {3,6,9} on the 15, 18 and 25 m orbits at
# 30, 36 and 50 m/s (eq. (10)); subgroups {1,2,3}, {4,5,6}, {7,8,9} led by 1, 4 and 7,
# each a chain (2 seeks 1, 3 seeks 2) under law (7) with beta0 = pi/2 on the actual
# agents (no virtual agents), so that each subgroup forms a radial line.
# variant: phase. cos(beta) is the same on the leader's radial line and on its mirror
# through the target, and the paper's (7) settles on the mirror (0/20 seeds; README).
# The phase variant regulates the same set-point by kappa sin(phi - phi_s) on the angle
# at the target. `variant: paper` gives the paper's law back.
# Random starts (spawn seed 1; `mavformation sweep` tries others). Chosen here: target
# 2 m/s towards 060 deg, 10 Hz reports with 0.3 m noise, 180 s: at 120 s the leaders were
# still converging in the final window (offline too), and runs over MAVLink landed 2 deg
# off simulate on them; by 180 s both agree within 0.7 deg.
# Over MAVLink (`run --sitl`) these vehicles need an airframe that can hold 81 deg of bank:
# a 0.02 s roll lag, rolls at up to 720 deg/s, a 100 Hz main loop (SCHED_LOOP_RATE), thrust
# to spare (trim throttle 8 %: 84 deg on the 25 m orbit), telemetry at 100 Hz.
name: fig8b-uniform-line
telemetry_hz: 75       # 100 Hz main loop: ArduPlane refuses intervals under 1.25 loop periods
duration_s: 180
step_s: 0.01
window_s: 10
gains: {k1: 1.0, k2: 5.0}
spawn: {seed: 1, min_range_m: 20, max_range_m: 60}
vehicles:
  - {id: 1, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 2, orbit_m: 18, airspeed_mps: 36, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 3, orbit_m: 25, airspeed_mps: 50, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 4, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 5, orbit_m: 18, airspeed_mps: 36, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 6, orbit_m: 25, airspeed_mps: 50, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 7, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 8, orbit_m: 18, airspeed_mps: 36, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 9, orbit_m: 25, airspeed_mps: 50, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
target:
  start: {x_m: 0, y_m: 0}
  motion:
    - {duration_s: 180, speed_mps: 2.0, heading_deg: 60}
  measurement: {rate_hz: 10, noise_m: 0.3, dropout: 0.02}
  accel_noise_mps2: 0.1   # the target keeps a constant velocity: a smooth estimate
formation:
  layers:
    - {name: leaders, law: chain_angle, members: [1, 4, 7], separation_deg: 60}
    - {name: group1, law: chain_angle, members: [1, 2, 3], beta0_deg: 90, virtual_agents: false, variant: phase}
    - {name: group2, law: chain_angle, members: [4, 5, 6], beta0_deg: 90, virtual_agents: false, variant: phase}
    - {name: group3, law: chain_angle, members: [7, 8, 9], beta0_deg: 90, virtual_agents: false, variant: phase}
# Tolerances are the moving-target bounds measured over 20 seeds (README); with a
# still target the same runs settle within 0.1 m and 0.5 deg.
tolerances: {range_m: 1.5, angle_deg: 10.0, distance_m: 1.5}   # angles live within 10 deg: the ripple (trap 5), worst 9.0 over random starts 0-19; means within 3.9
