# A bare list of pieces, without the mission around it.
- type: straight
  length_m: 5.0
  diameter_m: 0.3
- type: end
