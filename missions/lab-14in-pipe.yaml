# The paper's lab experiment (Kazeminasab et al., Sec. V-A, Figs. 3 and 9):
# a straight 14-in Sch 40 PVC pipe (inner diameter 13.124 in), dry, closed by an end cap.
# The robot starts with initial deviations phi = psi = 10 deg (Fig. 3), is stabilized by phase 1
# (LQR + wheel PID) at 10 cm/s, and stops, stabilized, about 14 in before the end of the pipe
# (Fig. 9), detected by its HC-SR04 ranger through the particle filter.
schema_version: 1
name: lab-14in-pipe
description: Paper lab experiment, 14-in PVC pipe, 10 cm/s, stop ~14 in before the end cap.
route:
  - type: straight
    length_m: 3.0
    diameter_in: 13.124
    material: pvc
    slope_deg: 0
    flow_m_per_s: 0
  - type: end
    kind: cap
sensors:
  medium: air
controller:
  speed_m_per_s: 0.10
  standoff_m: 0.3556
  # Gains produced by `pipebot tune pid missions/lab-14in-pipe.yaml`
  # (10 Hz bandwidth, margins 17.5 dB / 82.3 deg), then `pipebot tune lqr` on this file
  # (2 s target: settles in 0.120 s from phi = psi = 10 deg in the
  # nonlinear loop; the 0.7 damping ratio sets the weights). Re-running either reproduces them.
  lqr: {max_angle_deg: 2.0, max_rate_deg_per_s: 40.0, max_wheel_force_n: 1.165}
  pid: {kp_v_per_rad_per_s: 0.7583, ki_v_per_rad: 16.5, kd_v_s2_per_rad: 0.0,
        derivative_filter_hz: 20.0}
scenario:
  initial_phi_deg: 10
  initial_psi_deg: 10
