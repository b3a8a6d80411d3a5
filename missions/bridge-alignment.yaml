# Alignment: the formation lines up to fly through the one-UAV passage between light pole 4
# and pier 5 (4.0 m surface to surface), photographing both while the line is held.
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
planner: {particles: 100, waypoints: 7, iterations: 150, seed: 1}
