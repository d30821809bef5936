"""``ecpid audit``: claims about controllers, stated in a claims file, judged over seeds.

``schema`` (the file's tables) -> ``loading`` (read, validate, resolve against the
scenarios) -> ``plan.audit`` (the runs, through the sweep store) -> ``samples`` (the
per-seed values of each claim) -> ``statistics`` and ``rules`` (outcomes and verdicts)
-> ``why`` (the linear analysis) -> ``evidence``, ``figures`` and ``report``
(``verdicts.json``, ``report.md`` and PNGs). Modules import each other's submodules,
never this package. Design notes: ``docs/design.md`` (section ``ecpid.studies.audit``);
the file format: ``docs/claims.md``.
"""
