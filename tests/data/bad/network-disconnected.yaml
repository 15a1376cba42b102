# Graph form: the goal is on a main that no pipe joins to the start.
schema_version: 1
name: disconnected
network:
  nodes:
    - {id: A, position_m: [0, 0, 0]}
    - {id: B, position_m: [20, 0, 0]}
    - {id: C, position_m: [40, 0, 0]}
    - {id: D, position_m: [60, 0, 0]}
  pipes:
    - {id: AB, start: A, end: B, diameter_m: 0.3}
    - {id: CD, start: C, end: D, diameter_m: 0.3}
  start: A
  goal: D
