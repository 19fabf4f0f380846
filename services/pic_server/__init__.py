"""pic_server: paired on-board and scene camera images for the Web (§5.2)."""
