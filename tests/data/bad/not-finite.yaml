# Infinite and not-a-number values.
schema_version: 1
name: not-finite
route:
  - type: straight
    length_m: .inf
    diameter_m: .nan
  - type: end
