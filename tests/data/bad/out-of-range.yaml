# Values outside their allowed ranges.
schema_version: 1
name: out-of-range
route:
  - type: straight
    length_m: -5.0
    diameter_m: 0
    slope_deg: 95
  - type: bend
    angle_deg: -90
    direction: left
  - type: straight
    length_m: 2.0
    flow_m_per_s: 12
  - type: end
robot:
  mass_kg: -2
