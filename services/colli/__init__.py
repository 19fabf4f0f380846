"""colli: µDWA collision avoidance with virtual sensors from the map and the belief (paper §4.1)."""
