# Several independent mistakes: all are reported at once, in line order.
schema_version: 1
name: many-errors
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
    colour: red
  - type: bend
    angle_deg: 90
    direction: sideways
    radius_d: -1
  - type: straight
    length_m: abc
  - type: end
robot:
  wheel_radus_m: 0.04
controller:
  speed_m_per_s: -0.1
