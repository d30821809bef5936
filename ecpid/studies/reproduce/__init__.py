"""``ecpid reproduce``: the audit of the paper's claims file (``ecpid.studies.audit``) and its studies.

``settings`` (how it runs) -> ``studies`` (the claims file's ``[studies]``, validated)
-> ``plan.reproduce`` (the audit, then the study runs) -> ``evidence`` (their numbers)
-> ``report``, ``figures`` and ``why`` (``DIR/report.md`` and PNGs). Nothing of the paper
is in this code: its claims, reported figures and study grids are the claims file's.
Modules import each other's submodules, never this package.
"""
