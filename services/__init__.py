"""One package per module of Table 1: core.py (algorithm), node.py (bus wiring), app.py (HTTP)."""
