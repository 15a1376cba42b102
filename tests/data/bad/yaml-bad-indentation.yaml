# A key indented one space too far, so it does not line up with its siblings.
schema_version: 1
name: bad-indentation
route:
  - type: straight
    length_m: 5.0
     diameter_m: 0.3
  - type: end
