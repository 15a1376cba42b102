# The robot is inserted into a straight pipe: a route cannot begin with a bend.
schema_version: 1
name: starts-with-bend
route:
  - type: bend
    angle_deg: 90
    direction: left
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: end
