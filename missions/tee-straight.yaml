# A T-junction passed straight along its run: the branch opening is on the robot's left, so one wheel
# crosses it without wall contact and the ranger sees no axial echo; the CT entry says "straight" and
# the robot keeps to phase 1 dynamics through it (phase 2 with equal wheel speeds).
schema_version: 1
name: tee-straight
description: A tee passed straight (branch on the left), then a straight to an end cap.
route:
  - {type: straight, length_m: 5.0, diameter_m: 0.30, material: cast_iron, flow_m_per_s: 0.2}
  - {type: tee, branch_side: left, exit: run, branch_diameter_m: 0.30}
  - {type: straight, length_m: 4.0}
  - {type: end, kind: cap}
sensors:
  medium: water
controller:
  speed_m_per_s: 0.2
