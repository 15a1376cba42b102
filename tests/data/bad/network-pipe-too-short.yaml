# Graph form: a pipe length shorter than the straight distance between its nodes.
schema_version: 1
name: pipe-too-short
network:
  nodes:
    - {id: A, position_m: [0, 0, 0]}
    - {id: B, position_m: [20, 0, 0]}
  pipes:
    - {id: AB, start: A, end: B, diameter_m: 0.3, length_m: 12}
  start: A
  goal: B
