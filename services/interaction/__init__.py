"""interaction: the on-board interface of Table 1 — buttons, sound, showpic (screen) and pantilt (§5.1)."""
