# Graph form: a position with two coordinates, a negative bend radius, a pipe without a
# diameter, and no start node.
schema_version: 1
name: bad-network-values
network:
  nodes:
    - {id: A, position_m: [0, 0]}
    - {id: B, position_m: [20, 0, 0], bend_radius_d: -1}
  pipes:
    - {id: AB, start: A, end: B}
  goal: B
