"""What ``ecpid reproduce`` runs: the plants, scenarios and controllers it compares, and
the :class:`Settings` (seeds, grids, levels, where it writes) of one reproduction."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ecpid.checks import check_choice, check_positive_int
from ecpid.errors import argument_error
from ecpid.files import output_folder
from ecpid.studies.backends import BACKENDS, import_ray

#: Plants compared, in report order (each selected by the override ``plant=...``).
PLANTS: tuple[str, ...] = ("ideal", "mujoco")
#: The car's other tyre model, run beside the default one for the car's claims only: the
#: report says for each car verdict whether it depends on the tyre model.
TYRE_VARIANT = "mujoco_contact"
PLANT_LABELS = {"ideal": "ideal twin", "mujoco": "MuJoCo", TYRE_VARIANT: "MuJoCo, contact tyres"}
PLANT_PHRASES = {"ideal": "on the ideal twin", "mujoco": "under MuJoCo",
                 TYRE_VARIANT: "under MuJoCo with contact tyres"}
#: The paper's car experiment (Table 2).
TABLE_SCENARIO = "ackermann_paper"
#: A Table-2-style step the MuJoCo car's tyres can follow (shown beside Table 2).
CAR_STEP_SCENARIO = "ackermann_step"
PAN_TILT_SCENARIO = "pan_tilt_paper"
PAN_TILT_DISTURBED = "pan_tilt_disturbed"
PAN_TILT_STEP = "pan_tilt_step"
#: Scenarios run directly (traces kept for figures), in report order.
DIRECT_SCENARIOS = (TABLE_SCENARIO, CAR_STEP_SCENARIO, PAN_TILT_SCENARIO, PAN_TILT_DISTURBED,
                    PAN_TILT_STEP)
#: The paper's classical PID (textbook: no anti-windup, derivative on error).
BASELINE = "pid"
#: A tuned EC-PIDUNN is compared with the PID tuned the same way, where the scenario has it.
TUNED_BASELINES = {"ecpidunn_tuned": "pid_tuned"}
#: The untrained EC-PIDUNN modes whose seeds and options are swept.
UNTRAINED = ("ecpidunn", "ecpidunn_ref")
#: Seed robustness: the paper's two experiments and the two step scenarios.
SEED_SCENARIOS = (TABLE_SCENARIO, CAR_STEP_SCENARIO, PAN_TILT_STEP, PAN_TILT_DISTURBED)
#: The car scenarios among them: also run with the car's other tyre model.
CAR_SCENARIOS = (TABLE_SCENARIO, CAR_STEP_SCENARIO)
STEP_SCENARIOS = (CAR_STEP_SCENARIO, PAN_TILT_STEP)
#: tau x rho0 sensitivity: the pan-tilt step (the report says why).
SENSITIVITY_SCENARIO = PAN_TILT_STEP
#: Robustness scenarios: sensor noise std per loop at level 1, and the scenario whose
#: disturbances (scaled by the level) are added.
ROBUSTNESS = {
    PAN_TILT_SCENARIO: ({"pan": 1e-3, "tilt": 1e-3}, PAN_TILT_DISTURBED),  # rad
    CAR_STEP_SCENARIO: ({"speed": 0.1, "yaw": 2e-3}, "ackermann_paper_disturbed"),  # m/s, rad
}

#: The linear analysis (``ecpid analyze``) behind the report's "Why" section: these
#: scenarios on these plant variants (the twin in both Euler orders, and MuJoCo).
ANALYSIS_SCENARIOS = (PAN_TILT_SCENARIO, PAN_TILT_STEP, TABLE_SCENARIO, CAR_STEP_SCENARIO)
VARIANTS: dict[str, dict[str, Any]] = {
    "ideal": {"plant": "ideal"},
    "ideal_euler": {"plant": "ideal", "physics.integrator": "euler"},
    "mujoco": {"plant": "mujoco"},
}
VARIANT_LABELS = {"ideal": "ideal twin (semi-implicit)", "ideal_euler": "ideal twin (explicit Euler)",
                  "mujoco": "MuJoCo"}
#: Control-period study: control periods (s) per step scenario. The car's start at its
#: MuJoCo timestep, 2 ms (a period must be a multiple of it), and include the authors' 0.1 s.
PERIOD_SCENARIOS = (PAN_TILT_STEP, CAR_STEP_SCENARIO)
PERIODS = {PAN_TILT_STEP: (0.001, 0.002, 0.005, 0.01, 0.02, 0.05),
           CAR_STEP_SCENARIO: (0.002, 0.004, 0.01, 0.02, 0.05, 0.1)}
QUICK_PERIODS = {PAN_TILT_STEP: (0.002, 0.01, 0.05), CAR_STEP_SCENARIO: (0.01, 0.05, 0.1)}

DEFAULT_SEEDS = 100
QUICK_SEEDS = 3
DEFAULT_OUT = "runs/reproduce"


@dataclass(frozen=True)
class Settings:
    """What one reproduction runs; :func:`make_settings` gives the defaults."""

    out: Path
    seeds: int
    jobs: int | None
    backend: str
    quick: bool
    tau_values: tuple[float, ...]
    rho0_scales: tuple[float, ...]  # multiples of the scenario's rho0
    levels: tuple[float, ...]  # noise and disturbance levels (multiples of level 1)
    periods: dict[str, tuple[float, ...]] | None = None  # control-period study, per scenario (s)

    def command(self) -> str:
        """The command line that reproduces this report."""
        parts = ["ecpid reproduce"] + ([] if self.out == Path(DEFAULT_OUT) else [f"--out {self.out}"])
        if self.quick:
            parts.append("--quick")
        if self.seeds != (QUICK_SEEDS if self.quick else DEFAULT_SEEDS):
            parts.append(f"--seeds {self.seeds}")
        if self.backend != "local":
            parts.append(f"--backend {self.backend}")
        return " ".join(parts)


def make_settings(*, out: str | Path = DEFAULT_OUT, seeds: int | None = None, jobs: int | None = None,
                  backend: str = "local", quick: bool = False) -> Settings:
    """Defaults (full) or the reduced ``quick`` set: 3 seeds, 2 x 2 grid, 2 levels.

    ``seeds``: seeds 0..seeds-1 of the seed sweeps; ``jobs``: parallel runs (None: all
    cores); ConfigError naming the argument when one is bad (a missing Ray included).
    """
    if seeds is None:
        seeds = QUICK_SEEDS if quick else DEFAULT_SEEDS
    _checked("seeds", check_positive_int, seeds)
    if jobs is not None:
        _checked("jobs", check_positive_int, jobs)
    _checked("backend", check_choice, backend, BACKENDS)
    if backend == "ray":
        import_ray()  # a missing extra is reported before any work
    if quick:
        return Settings(Path(out), seeds, jobs, backend, True, (0.5, 2.0), (0.3, 3.0), (0.0, 3.0),
                        dict(QUICK_PERIODS))
    return Settings(Path(out), seeds, jobs, backend, False, (0.25, 0.5, 1.0, 2.0, 4.0),
                    (0.1, 0.3, 1.0, 3.0, 10.0), (0.0, 1.0, 3.0, 10.0), dict(PERIODS))


def _checked(name: str, check, *args):
    """``check(name, *args)``, its ValueError as a ConfigError on argument ``name``."""
    try:
        return check(name, *args)
    except ValueError as error:
        raise argument_error(name, error) from None


def plant_overrides(plant: str) -> dict[str, Any]:
    """The overrides that select ``plant`` (``ideal`` or ``mujoco``, a key of
    :data:`VARIANTS` such as ``ideal_euler``, or ``TYRE_VARIANT``: the MuJoCo car on
    MuJoCo's contact friction, for car scenarios only).

    The ideal twin's integrator needs no pinning: the validated scenario carries the
    resolved order, so a stored sweep run (hashed on it) never stands for another one."""
    if plant == TYRE_VARIANT:
        return {"plant": "mujoco", "model_params.tyre_model": "contact"}
    return dict(VARIANTS[plant])


def prepare_output(settings: Settings) -> Path:
    """Create the report folder and prove it writable, before any work (ConfigError if not)."""
    out = settings.out.resolve()
    return output_folder(out.parent, out.name)
