# A reducer to a pipe wider than the robot's arms can reach (limit set in the robot section).
schema_version: 1
name: pipe-too-large
robot:
  max_pipe_diameter_m: 0.40
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.30
  - type: reducer
    diameter_m: 0.50
  - type: straight
    length_m: 5.0
  - type: end
