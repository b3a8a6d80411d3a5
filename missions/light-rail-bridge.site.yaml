# The light-rail-bridge inspection site of Hoang et al., "Reconfigurable Multi-UAV Formation
# Using Angle-Encoded PSO" (Section IV): the workspace rectangle is the paper's; the paper gives
# NO coordinates, radii or heights for the 12 numbered structures, so the layout below is
# invented to be plausible and to contain the passages the paper flies through:
#   - a one-UAV-wide passage between light pole 4 and pier 5 (alignment),
#   - a gap between pier 1 and pole 2 (rotation),
#   - a gap between tree 9 and power pole 8, east of pier 3 (shrink).
# Survey the real site (centres, trunk/canopy radii, heights) before flying anywhere near it.
# The bridge deck between the piers is NOT in this file yet, though the site model can hold it
# (a `structures:` slab: footprint, base, top): with it the return proof refuses the shipped
# missions, rightly, because a vehicle whose GCS is lost while under the deck climbs into it on
# its own RTL (the GCS's own return flies on along the plan out from under it first).  See
# docs/method.md, "Overheads".  Keep the altitude band below the deck.
#
# Positions are ENU metres from the workspace's south-west corner; radius and height in metres.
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
