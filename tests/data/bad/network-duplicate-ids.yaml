# Graph form: two nodes with one id, a pipe looping back to its own node.
schema_version: 1
name: duplicate-ids
network:
  nodes:
    - {id: A, position_m: [0, 0, 0]}
    - {id: B, position_m: [20, 0, 0]}
    - {id: B, position_m: [40, 0, 0]}
  pipes:
    - {id: AB, start: A, end: B, diameter_m: 0.3}
    - {id: BB, start: B, end: B, diameter_m: 0.3}
  start: A
  goal: B
