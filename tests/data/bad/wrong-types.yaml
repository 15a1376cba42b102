# Text where numbers are expected, a fraction where a count is expected, a word for a switch.
schema_version: 1
name: wrong-types
route:
  - type: straight
    length_m: five
    diameter_m: 0.3
  - type: end
controller:
  speed_m_per_s: fast
filter:
  n_particles: 500.5
  recovery: maybe
