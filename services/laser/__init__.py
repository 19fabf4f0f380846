"""laser: the laserServer of Table 1 — two back-to-back 180° range finders merged into one 360° scan."""
