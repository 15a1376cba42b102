# A reducer that does not say what it reduces to.
schema_version: 1
name: reducer-without-diameter
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: reducer
    length_m: 0.2
  - type: straight
    length_m: 2.0
  - type: end
