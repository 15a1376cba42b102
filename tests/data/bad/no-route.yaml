# Neither a route nor a network.
schema_version: 1
name: no-route
controller:
  speed_m_per_s: 0.1
