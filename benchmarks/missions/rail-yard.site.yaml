# A benchmark site, not a surveyed one: a rail yard with two rows of catenary masts (north 30 and
# 70, every 10 m, each row with one pair of masts 3.9 m apart), five trees, a signal box and a
# footbridge overhead.  Many obstacles and several structures for benchmarks/planner.py
# (issue 11, point 5); ENU metres from the workspace's south-west corner (the light-rail-bridge
# workspace).
description: Rail yard with catenary masts (benchmark, invented)
workspace:
  corners:
    - {lat: -33.87601, lon: 151.191182}
    - {lat: -33.875086, lon: 151.192676}
  origin: {lat: -33.87601, lon: 151.191182, alt: 0.0}
obstacles:
  - {label: "S0", kind: pole, east: 10.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S1", kind: pole, east: 20.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S2", kind: pole, east: 30.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S3", kind: pole, east: 40.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S4", kind: pole, east: 50.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S6a", kind: pole, east: 60.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S6b", kind: pole, east: 63.90, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S6", kind: pole, east: 70.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S7", kind: pole, east: 80.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S8", kind: pole, east: 90.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S9", kind: pole, east: 100.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S10", kind: pole, east: 110.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S11", kind: pole, east: 120.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "S12", kind: pole, east: 130.00, north: 30.00, radius: 0.2, height: 12.0}
  - {label: "N0", kind: pole, east: 15.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N1", kind: pole, east: 25.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N2", kind: pole, east: 35.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N3", kind: pole, east: 45.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N4", kind: pole, east: 55.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N5", kind: pole, east: 65.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N6", kind: pole, east: 75.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N7", kind: pole, east: 85.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N8a", kind: pole, east: 95.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N8b", kind: pole, east: 98.90, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N9", kind: pole, east: 105.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N10", kind: pole, east: 115.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "N11", kind: pole, east: 125.00, north: 70.00, radius: 0.2, height: 12.0}
  - {label: "T1", kind: tree, east: 30.0, north: 50.0, radius: 2.0, height: 14.0}
  - {label: "T2", kind: tree, east: 75.0, north: 45.0, radius: 1.5, height: 12.0}
  - {label: "T3", kind: tree, east: 110.0, north: 55.0, radius: 2.0, height: 14.0}
  - {label: "T4", kind: tree, east: 50.0, north: 15.0, radius: 1.5, height: 12.0}
  - {label: "T5", kind: tree, east: 120.0, north: 88.0, radius: 1.5, height: 12.0}
structures:
  - label: signal-box
    kind: building
    shape: prism
    footprint: [{east: 20.0, north: 78.0}, {east: 32.0, north: 78.0}, {east: 32.0, north: 90.0}, {east: 20.0, north: 90.0}]
    top: 9.0
  - label: footbridge
    kind: deck
    shape: slab
    footprint: [{east: 40.0, north: 5.0}, {east: 44.0, north: 5.0}, {east: 44.0, north: 97.0}, {east: 40.0, north: 97.0}]
    base: 16.0
    top: 17.0
