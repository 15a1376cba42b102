# Piece types that do not exist: a typo, a trade word, a made-up word, and a list.
schema_version: 1
name: unknown-piece-type
route:
  - type: straigth
    length_m: 5.0
    diameter_m: 0.3
  - type: elbow
    angle_deg: 90
    direction: left
  - type: valve
  - type: [end]
