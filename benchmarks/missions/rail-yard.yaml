# Benchmark mission (issue 11, point 5): many obstacles, two gaps and turns.  From the west
# between the mast rows, south through the S6a-S6b pair as a line, east along the south of the
# yard, north across the south row (its masts 10 m apart: the formation fits), north through the
# N8a-N8b pair rotated into the vertical plane, then west past the signal box to the goal.
name: rail-yard
description: South through the S6 pair aligned, north through the N8 pair rotated, back west.
site: rail-yard.site.yaml
start: {east: 8.0, north: 50.0, up: 11.0}
goal:  {east: 10.0, north: 92.0, up: 11.0}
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
  approach_distance: 14.0
  departure_distance: 12.0
  rotation_angle_deg: 90
  gaps:
    - {between: ["S6a", "S6b"], shape: alignment, heading_deg: 180}
    - {between: ["N8a", "N8b"], shape: rotation, heading_deg: 0}
planner: {particles: 100, waypoints: 7, iterations: 150, seed: 1}
