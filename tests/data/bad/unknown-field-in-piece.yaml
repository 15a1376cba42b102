# A key that belongs to another kind of piece: a bend has no length or diameter.
schema_version: 1
name: wrong-piece-field
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: bend
    angle_deg: 90
    direction: left
    length_m: 0.5
  - type: end
