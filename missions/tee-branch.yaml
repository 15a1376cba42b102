# A T-junction taken into its branch: the robot comes along the run of a 300 mm tee and turns right
# into the 300 mm branch around the tee's sharp corner (centreline radius D/2), steered by VVA and
# ended by the error check at 90 deg; the run continues past the tee but is not taken.
schema_version: 1
name: tee-branch
description: A tee taken into its right-hand branch, then a straight to an end cap.
route:
  - {type: straight, length_m: 5.0, diameter_m: 0.30, material: cast_iron, flow_m_per_s: 0.2}
  - {type: tee, branch_side: right, exit: branch, branch_diameter_m: 0.30}
  - {type: straight, length_m: 4.0}
  - {type: end, kind: cap}
sensors:
  medium: water
controller:
  speed_m_per_s: 0.2
