"""Running scenarios and evaluating their runs: the runner (``runner``), a run's metrics
per setpoint segment (``metrics``) and the linear analysis of a scenario's loops
(``linear``). Above ``sim`` (scenarios, the closed loop, results) and ``analysis``
(functions of arrays)."""
