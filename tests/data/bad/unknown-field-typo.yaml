# Misspelt keys in a route piece, in the robot, and a misspelt section name.
schema_version: 1
name: typos
route:
  - type: straight
    lenght_m: 5.0
    diameter_m: 0.3
    materal: pvc
  - type: end
robot:
  wheel_radus_m: 0.04
controler:
  speed_m_per_s: 0.1
