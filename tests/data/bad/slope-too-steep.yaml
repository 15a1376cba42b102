# A heavy robot on a steep climb: its wheels' grip (3 x friction x spring force) cannot hold it.
schema_version: 1
name: slope-too-steep
robot:
  mass_kg: 10
  friction_coefficient: 0.5
  spring_normal_force_n: 35
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: straight
    length_m: 5.0
    slope_deg: 45
  - type: end
