"""Studies over many runs: ``sweep`` (grids x seeds), ``tune`` (Optuna), ``reproduce``
(the paper's claims), on the execution ``backends`` (process pool, Ray)."""
