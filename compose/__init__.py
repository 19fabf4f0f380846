"""Deployments: which services run where, the supervisor, the lockstep runner and the `rhino` command."""
