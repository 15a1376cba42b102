# A single long-radius 90 deg elbow (R = 1.5 D) in a 300 mm ductile-iron main: the robot runs phase 1
# (LQR + wheel PID) on the straight, the particle filter sees the elbow's outer wall coming in the
# ranger, the supervisor switches to phase 2 (VVA wheel-speed allocation) at the elbow, the error check
# ends phase 2 when the gyro has measured the 90 deg turn, and the robot stops before the end cap.
schema_version: 1
name: bend-90
description: One 90 deg long-radius elbow to the left in a 300 mm main, then an end cap.
route:
  - {type: straight, length_m: 6.0, diameter_m: 0.30, material: ductile_iron, flow_m_per_s: 0.3}
  - {type: bend, angle_deg: 90, radius_d: 1.5, direction: left}
  - {type: straight, length_m: 4.0}
  - {type: end, kind: cap}
sensors:
  medium: water
controller:
  speed_m_per_s: 0.2
  # Gains produced by `pipebot tune pid missions/bend-90.yaml`
  # (10 Hz bandwidth, margins 17.5 dB / 82.3 deg), then `pipebot tune lqr` on this file
  # (2 s target: settles in 0.115 s from phi = psi = 10 deg in the
  # nonlinear loop; the 0.7 damping ratio sets the weights). Re-running either reproduces them.
  lqr: {max_angle_deg: 2.0, max_rate_deg_per_s: 40.0, max_wheel_force_n: 1.252}
  pid: {kp_v_per_rad_per_s: 0.7583, ki_v_per_rad: 16.5, kd_v_s2_per_rad: 0.0,
        derivative_filter_hz: 20.0}
