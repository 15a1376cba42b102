"""Pure numerical core: route geometry, dynamics, control, sensors, filter, simulation. No IO."""
