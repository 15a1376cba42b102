# A file written for a newer mission format.
schema_version: 2
name: from-the-future
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: end
