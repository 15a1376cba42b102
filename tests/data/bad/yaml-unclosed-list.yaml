# A flow list opened with '[' and never closed.
schema_version: 1
name: unclosed-list
route:
  - type: straight
    length_m: [5.0
    diameter_m: 0.3
  - type: end
