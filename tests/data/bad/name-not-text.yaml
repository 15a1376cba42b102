# A name that YAML reads as a number, and a route given as a single mapping.
schema_version: 1
name: 2024
route:
  type: straight
  length_m: 5.0
  diameter_m: 0.3
