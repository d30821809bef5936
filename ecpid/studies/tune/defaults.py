"""A tuning study's choices and defaults as plain values (no imports), so that
``ecpid tune --help`` shows them without loading the simulation."""

#: The objectives a study can minimise (``objectives`` defines them).
OBJECTIVES = ("itae", "step")
DEFAULT_OBJECTIVE = "itae"
#: Seconds of ``step`` cost per percentage point of overshoot.
OVERSHOOT_WEIGHT = 0.1
#: Finished trials in total, earlier runs of the study included.
DEFAULT_TRIALS = 100
#: Each trial is the median over seeds ``0..DEFAULT_SEEDS-1``.
DEFAULT_SEEDS = 5
#: Output folder; a study writes into ``DEFAULT_OUT/<study>/``.
DEFAULT_OUT = "runs/tune"
