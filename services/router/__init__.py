"""router: the communication pipeline over the low-bandwidth radio link of Table 1 (§2)."""
