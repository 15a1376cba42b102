# Both route forms at once.
schema_version: 1
name: route-and-network
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: end
network:
  nodes:
    - {id: A, position_m: [0, 0, 0]}
    - {id: B, position_m: [5, 0, 0]}
  pipes:
    - {id: AB, start: A, end: B, diameter_m: 0.3}
  start: A
  goal: B
