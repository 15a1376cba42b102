# Graph form: pipes naming nodes that do not exist, and a goal that does not exist.
schema_version: 1
name: unknown-node
network:
  nodes:
    - {id: A, position_m: [0, 0, 0]}
    - {id: B, position_m: [20, 0, 0]}
    - {id: C, position_m: [20, 20, 0]}
  pipes:
    - {id: AB, start: A, end: B, diameter_m: 0.3}
    - {id: BC, start: BB, end: C, diameter_m: 0.3}
    - id: CD
      start: C
      end: D
      diameter_m: 0.3
  start: A
  goal: Z
