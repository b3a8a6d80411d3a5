# The light-rail-bridge inspection site of Hoang et al., "Reconfigurable Multi-UAV Formation
# Using Angle-Encoded PSO" (Section IV): the workspace rectangle is the paper's; the paper gives
# NO coordinates, radii or heights for the 12 numbered structures, so the layout below is
# invented to be plausible and to contain the passages the paper flies through:
#   - a one-UAV-wide passage between light pole 4 and pier 5 (alignment),
#   - a gap between pier 1 and pole 2 (rotation),
#   - a gap between tree 9 and power pole 8, east of pier 3 (shrink).
# Survey the real site (centres, trunk/canopy radii, heights) before flying anywhere near it.
# The bridge deck is an overhead slab on the piers' tops (16 m), 7 m wide, crossing the whole
# site north-south: every mission passes under it.  The return proof shows no return climbs into
# it (the GCS's own return flies on out from under it first; a vehicle on its own GCS failsafe
# brakes and hovers there, FS_GCS_ENABLE 7, for the pilot: see docs/method.md, "Overheads").
#
# Positions are ENU metres from the workspace's south-west corner; radius and heights in metres
# (a structure's base and top are above the ENU origin).
description: Light rail bridge, Sydney (layout illustrative)
workspace:
  corners:
    - {lat: -33.87601, lon: 151.191182}
    - {lat: -33.875086, lon: 151.192676}
  origin: {lat: -33.87601, lon: 151.191182, alt: 0.0}
obstacles:
  - {label: "1",  kind: pier,       east: 85.0,  north: 15.0,  radius: 1.0,  height: 16.0}
  - {label: "2",  kind: pole,       east: 85.0,  north: 19.95, radius: 0.15, height: 16.0}
  - {label: "3",  kind: pier,       east: 85.0,  north: 40.0,  radius: 1.0,  height: 16.0}
  - {label: "4",  kind: light_pole, east: 85.0,  north: 70.15, radius: 0.15, height: 16.0}
  - {label: "5",  kind: pier,       east: 85.0,  north: 65.0,  radius: 1.0,  height: 16.0}
  - {label: "6",  kind: pier,       east: 85.0,  north: 90.0,  radius: 1.0,  height: 16.0}
  - {label: "7",  kind: pole,       east: 40.0,  north: 62.0,  radius: 0.2,  height: 8.0}
  - {label: "8",  kind: power_pole, east: 108.0, north: 56.55, radius: 0.15, height: 16.0}
  - {label: "9",  kind: tree,       east: 108.0, north: 50.0,  radius: 1.5,  height: 16.0}
  - {label: "10", kind: power_pole, east: 120.0, north: 28.0,  radius: 0.15, height: 14.0}
  - {label: "11", kind: tree,       east: 30.0,  north: 32.0,  radius: 2.0,  height: 10.0}
  - {label: "12", kind: pole,       east: 60.0,  north: 95.0,  radius: 0.2,  height: 6.0}
structures:
  - label: deck
    kind: deck
    shape: slab
    footprint: [{east: 81.5, north: 1.0}, {east: 88.5, north: 1.0}, {east: 88.5, north: 101.0}, {east: 81.5, north: 101.0}]
    base: 16.0
    top: 17.5
