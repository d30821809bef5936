"""Simulation: scenario files to validated scenarios (``schema``, ``loading``, ``scenario``),
the closed loop (``loop``) and the one result type (``results``)."""
