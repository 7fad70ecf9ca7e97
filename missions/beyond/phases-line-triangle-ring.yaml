# Formation pattern switching (issue 15; the paper's own next step): Fig. 8(a)'s balanced
# lines, then triangles, then one balanced ring of all nine, flown in one mission.
# Vehicles, orbits and airspeeds are Fig. 8(a)'s: {1,4,7}, {2,5,8}, {3,6,9} on the 15, 18
# and 25 m orbits at 30, 36 and 50 m/s, V/rho = 2 rad/s for all (eq. (10)), so virtual
# agents (11) can link any two orbits in every phase.
# 1. lines: Fig. 8(a) itself (leaders balanced (13), subgroups radial lines by (7), phase variant).
# 2. triangles: once the lines have held every tolerance for 10 s (at most 90 s after they
#    began), each subgroup becomes a triangle by (16) with virtual agents, two 10 m sides.
# 3. ring: once the triangles have held for 10 s, all nine in one ring (14) with virtual
#    agents, 40 deg apart at the target.
# Each switch is blended over 5 s (docs/phases.md); the report judges each phase on the
# last window_s before it ended.
name: phases-line-triangle-ring
telemetry_hz: 75
duration_s: 300
step_s: 0.01
window_s: 10
gains: {k1: 1.0, k2: 5.0}
spawn: {seed: 1, min_range_m: 20, max_range_m: 60}
vehicles:
  - {id: 1, altitude_m: 100, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 2, altitude_m: 115, orbit_m: 18, airspeed_mps: 36, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 3, altitude_m: 130, orbit_m: 25, airspeed_mps: 50, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 4, altitude_m: 100, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 5, altitude_m: 115, orbit_m: 18, airspeed_mps: 36, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 6, altitude_m: 130, orbit_m: 25, airspeed_mps: 50, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 7, altitude_m: 100, orbit_m: 15, airspeed_mps: 30, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 8, altitude_m: 115, orbit_m: 18, airspeed_mps: 36, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
  - {id: 9, altitude_m: 130, orbit_m: 25, airspeed_mps: 50, roll_limit_deg: 88, airframe: {roll_tau_s: 0.02, roll_rate_max_dps: 720, loop_rate_hz: 100, trim_throttle_pct: 8}}
target:
  start: {x_m: 0, y_m: 0}
  motion:
    - {duration_s: 300, speed_mps: 2.0, heading_deg: 60}
  measurement: {rate_hz: 10, noise_m: 0.3, dropout: 0.02}
  accel_noise_mps2: 0.1
phases:
  - name: lines
    layers:
      - {name: leaders, law: all_to_all, members: [1, 4, 7]}
      - {name: group1, law: chain_angle, members: [1, 2, 3], beta0_deg: 90, virtual_agents: false, variant: phase}
      - {name: group2, law: chain_angle, members: [4, 5, 6], beta0_deg: 90, virtual_agents: false, variant: phase}
      - {name: group3, law: chain_angle, members: [7, 8, 9], beta0_deg: 90, virtual_agents: false, variant: phase}
  - name: triangles
    start: {settled_for_s: 10, timeout_s: 90}
    layers:
      - {name: leaders, law: all_to_all, members: [1, 4, 7]}
      - {name: group1, law: chain_distance, members: [1, 2, 3], separation_m: 10}
      - {name: group2, law: chain_distance, members: [4, 5, 6], separation_m: 10}
      - {name: group3, law: chain_distance, members: [7, 8, 9], separation_m: 10}
  - name: ring
    start: {settled_for_s: 10, timeout_s: 90}
    layers:
      - {name: all, law: ring, members: [1, 2, 3, 4, 5, 6, 7, 8, 9]}
# Vehicles on different orbits cross each other's tracks while the pattern changes (0.1 m
# apart in the plane at 37 s): each orbit flies at its own altitude, 15 m apart, and the
# closest approach is counted within one altitude band only (docs/separation.md).
avoidance: {enabled: false, vertical_separation_m: 10}
tolerances: {range_m: 1.5, angle_deg: 16.0, distance_m: 2.0}   # live: leaders' gaps within 16 deg, sides within 2 m, as Fig. 8(a)/(c) hold them; a phase settles once inside (13.2 deg, 1.92 m at worst in 4 flights)
