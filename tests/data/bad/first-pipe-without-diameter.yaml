# The first pipe does not say its diameter (later pipes inherit it, the first cannot).
schema_version: 1
name: no-first-diameter
route:
  - type: straight
    length_m: 5.0
    material: pvc
  - type: end
