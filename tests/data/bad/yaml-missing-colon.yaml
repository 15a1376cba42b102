# A key written without its ':'.
schema_version: 1
name: missing-colon
route
  - type: straight
