"""How one reproduction is run: which claims file (default: the paper's, shipped), where
it writes, seeds, jobs, backend, quick. What it runs is data: the claims file and its
``[studies]`` (``reproduce.studies``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ecpid.checks import check_choice, check_positive_int
from ecpid.errors import checked
from ecpid.files import output_folder
from ecpid.studies.backends import BACKENDS, import_ray

#: The shipped claims file of the paper (``scenarios/claims/ecpidunn_paper.toml``).
DEFAULT_CLAIMS = "ecpidunn_paper"
DEFAULT_OUT = "runs/reproduce"


@dataclass(frozen=True)
class Settings:
    """What one reproduction runs; :func:`make_settings` checks them. ``seeds`` None:
    the file's (its ``[studies.quick]`` seeds with ``quick``)."""

    out: Path
    seeds: int | None
    jobs: int | None
    backend: str
    quick: bool
    claims: str = DEFAULT_CLAIMS

    def command(self) -> str:
        """The command line that reproduces this report."""
        parts = ["ecpid reproduce"]
        if self.claims != DEFAULT_CLAIMS:
            parts.append(f"--claims {self.claims}")
        if self.out != Path(DEFAULT_OUT):
            parts.append(f"--out {self.out}")
        if self.quick:
            parts.append("--quick")
        if self.seeds is not None:
            parts.append(f"--seeds {self.seeds}")
        if self.backend != "local":
            parts.append(f"--backend {self.backend}")
        return " ".join(parts)


def make_settings(*, out: str | Path = DEFAULT_OUT, seeds: int | None = None, jobs: int | None = None,
                  backend: str = "local", quick: bool = False, claims: str | Path = DEFAULT_CLAIMS) -> Settings:
    """Checked settings; ConfigError naming the argument when one is bad (a missing Ray
    included). ``seeds``: seeds 0..seeds-1 of every claim and study; ``jobs``: parallel
    runs (None: all cores)."""
    if seeds is not None:
        checked("seeds", check_positive_int, seeds)
    if jobs is not None:
        checked("jobs", check_positive_int, jobs)
    checked("backend", check_choice, backend, BACKENDS)
    if backend == "ray":
        import_ray()  # a missing extra is reported before any work
    return Settings(Path(out), seeds, jobs, backend, bool(quick), str(claims))


def prepare_output(settings: Settings) -> Path:
    """Create the report folder and prove it writable, before any work (ConfigError if not)."""
    out = settings.out.resolve()
    return output_folder(out.parent, out.name)
