"""plan: the motion planner of Table 1 — value iteration with selective reset and bounding box (§4.2)."""
