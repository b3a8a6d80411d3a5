# Alignment: the formation lines up to fly through the one-UAV passage between light pole 4
# and pier 5 (4.0 m surface to surface), photographing both while the line is held.
# The line is 2.4 m apart (separation_margin 2.0 m beyond 2 r_Q) and GUID_TIMEOUT is 1.5 s: with
# the defaults (1.8 m, 0.5 s) one vehicle's lost link in the line brought its follower to 0.22 m
# on paper before the GCS could know (link_timeout 1.5 s); with these its return is proven.
# Site layout is illustrative (see light-rail-bridge.site.yaml).
name: bridge-alignment
description: Fly west to east through the 4-5 passage as a line, inspecting pier 5 and light pole 4.
site: light-rail-bridge.site.yaml
start: {east: 12.0, north: 75.0, up: 10.0}
goal:  {east: 128.0, north: 86.0, up: 10.0}
constraints:
  z_min: 7.0
  z_max: 15.0
  r_q: 0.5
  d_com: 30.0
  ground_speed: 3.0
  max_speed: 5.0
  max_accel: 2.5
  separation_margin: 2.0
inspection: {d_min: 1.0, d_max: 5.0}
formation:
  offsets: [[0, 2, 0], [-2, -1, 0], [2, -1, 0]]
reconfiguration:
  transition_distance: 1.0
  approach_distance: 16.0
  departure_distance: 16.0
  gaps:
    - between: ["4", "5"]
      shape: alignment
      inspect:
        - {surface: "5", heights: [9, 12], bearings_deg: [300, 60]}
        - {surface: "4", heights: [9, 12], bearings_deg: [120, 240]}
execution: {guid_timeout: 1.5}
planner: {particles: 100, waypoints: 7, iterations: 150, seed: 1}
