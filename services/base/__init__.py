"""base: the baseServer of Table 1 — motors, odometry, sonar ring, infrared, tactile."""
