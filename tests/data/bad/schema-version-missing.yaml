# No schema_version (and no name).
description: forgot the header
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: end
