"""What every worker of a local pool starts with: imported once by the server the workers
fork from (``backends``), so each worker begins with the simulation code imported and,
where kernels compile, numba's compiler ready (``compiled.prepare_compiler``). The server
ends with the process that started it (``backends.end_with_parent``), even mid-import."""

# MuJoCo first: importing it runs glfw's library check in a child process, which a server
# ended meanwhile would leave to print a BrokenPipeError traceback into the command's output.
import mujoco  # noqa: F401

from ecpid.studies.backends import end_with_parent

end_with_parent()  # before the imports that take the time (1-2 s)

import ecpid.studies.sweep  # noqa: E402, F401  (imported for the workers)
import ecpid.studies.tune.study  # noqa: E402, F401
from ecpid.compiled import prepare_compiler  # noqa: E402

prepare_compiler()
