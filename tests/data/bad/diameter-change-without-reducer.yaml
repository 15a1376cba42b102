# A straight of another diameter joined directly to the previous one.
schema_version: 1
name: no-reducer
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: straight
    length_m: 5.0
    diameter_in: 10
  - type: end
