# Graph form: the only way to the goal is a service pipe too small for the robot.
schema_version: 1
name: goal-behind-small-pipe
network:
  nodes:
    - {id: A, position_m: [0, 0, 0]}
    - {id: B, position_m: [20, 0, 0]}
    - {id: C, position_m: [40, 0, 0]}
  pipes:
    - {id: main, start: A, end: B, diameter_m: 0.3}
    - {id: service, start: B, end: C, diameter_in: 4}
  start: A
  goal: C
