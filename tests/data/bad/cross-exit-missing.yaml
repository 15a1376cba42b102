# A left exit on a cross whose branches point up and down.
schema_version: 1
name: cross-exit-missing
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: cross
    branch_axis: vertical
    exit: branch_left
  - type: straight
    length_m: 2.0
  - type: end
