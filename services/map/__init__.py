"""map: the laserint and map modules of Table 1 plus the obstacle-server — occupancy grids learned with
neural-network sensor interpretation, the integrated map and virtual obstacles (§3.2, §4.1.2)."""
