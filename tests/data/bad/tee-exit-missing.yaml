# A tee exit written as on a cross: a tee has one branch, on branch_side.
schema_version: 1
name: tee-exit-missing
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: tee
    exit: branch_left
  - type: straight
    length_m: 2.0
  - type: end
