# A bend turning more than 180 degrees, and one of zero degrees.
schema_version: 1
name: bend-too-far
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: bend
    angle_deg: 270
    direction: right
  - type: straight
    length_m: 2.0
  - type: bend
    angle_deg: 0
    direction: up
  - type: straight
    length_m: 2.0
  - type: end
