"""``ecpid reproduce``: the paper's experiments on the ideal twin and under MuJoCo, with verdicts.

``settings`` (what runs) -> ``plan.reproduce`` (the runs) -> ``evidence`` (their numbers)
-> ``claims`` (the verdicts) -> ``report`` and ``figures`` (``DIR/report.md`` and PNGs).
Modules import each other's submodules, never this package.
"""
