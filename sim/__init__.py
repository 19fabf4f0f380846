"""The simulated museum: world, robot dynamics, people, sensors and cameras (DESIGN §6)."""
