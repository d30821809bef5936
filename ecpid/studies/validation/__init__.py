"""The car's handling against CommonRoad's published vehicle models (MB, ST, KS): the
same manoeuvres, steering servo and speed hold on the MuJoCo car and on the oracles.

Design notes: ``docs/design.md`` (section ``ecpid.studies.validation``).
"""
