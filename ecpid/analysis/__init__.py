"""Analysis of traces (pure numpy): metrics of one signal, a run's per-segment metrics,
summaries over many runs."""
