# A route with no pieces.
schema_version: 1
name: empty-route
route: []
