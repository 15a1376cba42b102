# YAML anchors and merge keys may repeat a piece; a mistake in the merged copy is reported
# where it is written.
schema_version: 1
name: merge-key
route:
  - &pipe {type: straight, length_m: 5.0, diameter_m: 0.3, material: pvc}
  - {type: bend, angle_deg: 90, direction: left}
  - <<: *pipe
    length_m: -1
  - type: end
