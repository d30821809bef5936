"""What every worker of a local pool starts with: imported once by the server the workers
fork from (``backends``), so each worker begins with the simulation code imported and,
where kernels compile, numba's compiler ready (``compiled.prepare_compiler``)."""

import ecpid.studies.sweep  # noqa: F401  (imported for the workers)
import ecpid.studies.tune.study  # noqa: F401
from ecpid.compiled import prepare_compiler

prepare_compiler()
