# A diameter given twice, in metres and in inches.
schema_version: 1
name: both-diameters
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
    diameter_in: 12
  - type: tee
    exit: branch
    branch_side: left
    branch_diameter_m: 0.3
    branch_diameter_in: 12
  - type: straight
    length_m: 2.0
  - type: end
