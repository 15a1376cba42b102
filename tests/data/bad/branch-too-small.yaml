# A tee taken into a branch the robot does not fit.
schema_version: 1
name: branch-too-small
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: tee
    exit: branch
    branch_side: right
    branch_diameter_in: 4
  - type: straight
    length_m: 2.0
  - type: end
