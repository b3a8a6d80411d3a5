# Along the deck: the formation flies north beside the bridge, west of its piers, and photographs
# the west face of every pier it passes (the mission's top-level inspect: surfaces photographed
# wherever the path comes within the standoff band, with no gap to pass).  No reconfiguration:
# the triangle is held the whole way; its east UAV passes about 3 m from each pier.
# Site layout is illustrative (see light-rail-bridge.site.yaml).
name: bridge-deck
description: Fly north along the bridge's west side, photographing the west faces of piers 1, 3, 5 and 6.
site: light-rail-bridge.site.yaml
start: {east: 78.5, north: 6.0, up: 11.0}
goal:  {east: 78.5, north: 96.0, up: 11.0}
constraints:
  z_min: 7.0
  z_max: 15.0
  r_q: 0.5
  d_com: 30.0
  ground_speed: 2.0
  max_speed: 5.0
  max_accel: 2.5
inspection: {d_min: 1.0, d_max: 5.0}
formation:
  offsets: [[2, -1.5, -1.5], [2, 1.5, 1.5], [-4, 0, 0]]
reconfiguration:
  gaps: []
inspect:
  - {surface: "1", heights: [9, 13], bearings_deg: [240, 300]}
  - {surface: "3", heights: [9, 13], bearings_deg: [240, 300]}
  - {surface: "5", heights: [9, 13], bearings_deg: [240, 300]}
  - {surface: "6", heights: [9, 13], bearings_deg: [240, 300]}
planner: {particles: 100, waypoints: 7, iterations: 150, seed: 1}
