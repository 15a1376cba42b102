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
  # Gains produced by `pipebot tune pid missions/tee-branch.yaml`
  # (10 Hz bandwidth, margins 17.5 dB / 82.3 deg), then `pipebot tune lqr` on this file
  # (2 s target: settles in 0.115 s from phi = psi = 10 deg in the
  # nonlinear loop; the 0.7 damping ratio sets the weights). Re-running either reproduces them.
  lqr: {max_angle_deg: 2.0, max_rate_deg_per_s: 40.0, max_wheel_force_n: 1.252}
  pid: {kp_v_per_rad_per_s: 0.7583, ki_v_per_rad: 16.5, kd_v_s2_per_rad: 0.0,
        derivative_filter_hz: 20.0}
