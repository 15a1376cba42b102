# A quoted string that is never closed.
schema_version: 1
name: "unclosed-quote
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
