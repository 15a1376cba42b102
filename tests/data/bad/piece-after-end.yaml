# Pieces after the end cap.
schema_version: 1
name: piece-after-end
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: end
    kind: cap
  - type: straight
    length_m: 2.0
