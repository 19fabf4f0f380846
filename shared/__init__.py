"""The project's common package: bus, messages, clock, config, geometry, grid maps, node base."""
