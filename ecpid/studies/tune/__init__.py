"""Tuned baselines: Optuna searches a controller's parameters and writes the best as an overlay.

:func:`ecpid.studies.tune.study.tune` minimises an objective (``objectives``; smaller is
better) over a controller's gains and options (``space``), each trial scored as the median
over seeds ``0..K-1`` (``evaluation``), in a stored Optuna study (``storage``, ``optimize``),
and writes ``tuned.toml``, ``trials.csv`` and ``summary.json`` (``outputs``). A study is
resumable: ``trials`` counts every finished trial of the study, so calling it again with
the same arguments continues where it stopped.
"""
