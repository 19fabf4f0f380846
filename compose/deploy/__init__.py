"""`rhino deploy`: the whole system through a simulated day in the museum (paper §6, Table 6).

scenario.py decides what happens when (pure, seeded); statistics.py turns what happened into the table
(pure); runner.py carries the scenario out on the lockstep deployment; report.py draws the page.
"""
