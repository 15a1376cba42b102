# schema_version written as text.
schema_version: "1"
name: quoted-version
route:
  - type: straight
    length_m: 5.0
    diameter_m: 0.3
  - type: end
