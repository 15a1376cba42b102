# A piece without a type, and a piece that is a bare number.
schema_version: 1
name: missing-piece-type
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - angle_deg: 90
    direction: left
  - 3
  - type: end
