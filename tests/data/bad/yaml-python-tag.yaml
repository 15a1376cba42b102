# A Python object tag: mission files are loaded safely and never construct objects.
schema_version: 1
name: python-tag
route:
  - type: straight
    length_m: !!python/object/apply:os.system ["echo hi"]
    diameter_m: 0.3
  - type: end
