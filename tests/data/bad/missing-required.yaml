# Required keys left out: a straight's length and a bend's direction.
schema_version: 1
name: missing-keys
route:
  - type: straight
    diameter_m: 0.3
  - type: bend
    angle_deg: 90
  - type: straight
    length_m: 2.0
  - type: end
