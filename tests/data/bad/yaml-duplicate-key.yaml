# The same key twice in one mapping: YAML would silently keep the last one.
schema_version: 1
name: duplicate-key
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
    length_m: 50.0
  - type: end
name: duplicate-key-again
