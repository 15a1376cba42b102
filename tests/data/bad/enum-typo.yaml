# Misspelt choices: a direction, a material in capitals, an end kind.
schema_version: 1
name: enum-typo
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
    material: PVC
  - type: bend
    angle_deg: 90
    direction: lefft
  - type: straight
    length_m: 2.0
  - type: end
    kind: plug
