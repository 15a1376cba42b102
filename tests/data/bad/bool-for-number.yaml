# YAML reads yes/no as true/false; a length of "yes" is not a number.
schema_version: 1
name: bool-for-number
route:
  - type: straight
    length_m: yes
    diameter_m: 0.3
    flow_m_per_s: off
  - type: end
