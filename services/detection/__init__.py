"""detection: people from the unexpected readings (§3.1.7) and the horn when they block the way (§5.3)."""
