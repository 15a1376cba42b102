# A 6-in pipe: smaller than the robot's arms can close to (9 in by default).
schema_version: 1
name: pipe-too-small
route:
  - type: straight
    length_m: 5.0
    diameter_in: 6
  - type: end
