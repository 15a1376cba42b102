# A short-radius elbow sharper than the robot can pass (robot.min_bend_radius_d).
schema_version: 1
name: bend-radius-too-small
robot:
  min_bend_radius_d: 1.5
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: bend
    angle_deg: 90
    radius_d: 1.0
    direction: left
  - type: straight
    length_m: 2.0
  - type: end
