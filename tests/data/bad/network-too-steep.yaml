# Graph form: the only way to the goal climbs a vertical riser the heavy robot cannot hold.
schema_version: 1
name: too-steep-riser
robot:
  mass_kg: 10
  friction_coefficient: 0.5
  spring_normal_force_n: 35
network:
  nodes:
    - {id: A, position_m: [0, 0, 0]}
    - {id: B, position_m: [10, 0, 0]}
    - {id: C, position_m: [10, 0, 10]}
  pipes:
    - {id: main, start: A, end: B, diameter_m: 0.3}
    - {id: riser, start: B, end: C, diameter_m: 0.3}
  start: A
  goal: C
