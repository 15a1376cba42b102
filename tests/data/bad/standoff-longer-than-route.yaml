# A route shorter than the stand-off distance (default 0.3556 m) at which the robot stops.
schema_version: 1
name: standoff-too-long
route:
  - type: straight
    length_m: 0.3
    diameter_m: 0.3
  - type: end
