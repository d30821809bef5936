"""Mutation testing of ecpid's core modules against their fast tests (mutmut 3).

A mutant is a small change to the code (``<`` for ``<=``, ``k - delay`` for ``k + delay``,
a constant plus one, a call without one argument); it is *killed* when a test fails,
*survives* when every test passes. A survivor is a real change the tests let through:
kill it with a test that asserts the quantity it changes, or, if no behaviour can
differ, list it as equivalent in ``benchmarks/mutation_equivalent.txt``.

Usage (after ``pip install -e ".[test,mutation]"``)::

    python benchmarks/mutation.py run                  # every core module, then the report
    python benchmarks/mutation.py run 'ecpid.sim.loop.*' 'ecpid.analysis.*'   # some (mutmut names)
    python benchmarks/mutation.py run --survivors      # only the survivors again (after new tests)
    python benchmarks/mutation.py report               # the counts again, and what survived
    python benchmarks/mutation.py show NAME            # one mutant's diff (mutmut show)

What it mutates and runs: ``[tool.mutmut]`` in ``pyproject.toml``: the modules
``sim/loop.py``, ``sim/profiles.py``, ``sim/plan.py``, ``analysis/metrics.py``,
``analysis/segments.py``, ``controllers/*`` and ``plants/tyres.py``, against the fast
tests (``-m "not slow"``, without ecpid's own pytest plugin) of ``tests/sim``,
``tests/analysis``, ``tests/controllers``, ``tests/plants``, ``tests/experiment`` and
``tests/test_compiled.py``. mutmut copies the package into ``mutants/`` (git-ignored),
runs each mutant's tests only (those that call the function it changes) in a process
forked from one that has only collected them (``process_isolation = "forkserver"``), and
remembers its verdicts there: a second run tests only the functions changed since.

Two things this script does that plain ``mutmut run`` would not, so always run it:

- ``ECPID_COMPILE=0``: numba's kernels run as the Python they are written in (the same
  numbers, ``ecpid.compiled``). A compiled kernel would not be the mutant: numba compiles
  the source it finds and keeps the machine code in ``__pycache__``, keyed by the file's
  time stamp, and the compilation itself costs 1-2 s per kernel.
- mutmut 3 leaves every decorated function alone (a decorator may have side effects).
  ecpid's decorators, ``@kernel``, ``@kernel_with(twin)`` and ``@inline``
  (``ecpid.compiled``), have none, and
  the car's tyre law and EC-PIDUNN's laws are written under them; the script lets mutmut
  mutate such functions: the trampoline keeps the decorator, each mutant is the plain
  function (patches of ``mutmut.mutation.file_mutation``, written for mutmut 3.10).

Reading the report: per module, ``killed`` (a test failed), ``survived``, ``equivalent``
(survivors listed, with the reason, in ``benchmarks/mutation_equivalent.txt``),
``timeout`` (counts as killed: the mutant made the tests run far past their time), and
``no tests`` (no selected test calls the function). Then every survivor that is not
listed, with its line and change: each is a test to write. ``report`` exits 1 when there
is one, or when a listed equivalent no longer matches a surviving mutant (stale entry).

Time: on this 2-core machine with ``--max-children 2`` (the default here), a full run of
about 5,000 mutants (5,232 counted: docs/mutation.md) takes three hours or more the first time; a rerun after a change to one
function, seconds to minutes.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
EQUIVALENT = ROOT / "benchmarks" / "mutation_equivalent.txt"
#: The decorators of ``ecpid.compiled``: they wrap or mark a function and do nothing else
#: (``kernel_with(twin)`` is called with the kernel's interpreted twin).
OWN_DECORATORS = ("kernel", "kernel_with", "inline")
#: How mutmut's exit codes read here (its own names, with timeouts counted as killed).
KILLED = ("killed", "timeout", "caught by type check", "segfault")


def _patch_mutmut() -> None:
    """Let mutmut mutate functions decorated with ``@kernel`` / ``@kernel_with(...)`` /
    ``@inline`` only."""
    import libcst as cst
    from mutmut.mutation import file_mutation

    def name(decorator: cst.BaseExpression) -> str | None:
        if isinstance(decorator, cst.Call):
            decorator = decorator.func
        return decorator.value if isinstance(decorator, cst.Name) else None

    def own(function: cst.FunctionDef) -> bool:
        return bool(function.decorators) and all(name(d.decorator) in OWN_DECORATORS for d in function.decorators)

    skip = file_mutation.MutationVisitor._skip_node_and_children

    def skip_node_and_children(self, node):
        if isinstance(node, cst.FunctionDef) and own(node):
            return False  # its body is visited node by node, as an undecorated function's
        return skip(self, node)

    arrange = file_mutation.function_trampoline_arrangement

    def function_trampoline_arrangement(function, mutants, class_name):
        if not own(function):
            return arrange(function, mutants, class_name)
        # The mutants and the copy of the original stay plain functions (what the trampoline
        # calls); the trampoline, under the function's name, keeps the decorator.
        declarations, methods, assignments, names = arrange(function.with_changes(decorators=[]), mutants,
                                                            class_name)
        methods = list(methods)
        methods[0] = methods[0].with_changes(decorators=[*function.decorators, *methods[0].decorators])
        return declarations, methods, assignments, names

    file_mutation.MutationVisitor._skip_node_and_children = skip_node_and_children
    file_mutation.function_trampoline_arrangement = function_trampoline_arrangement


def _survivors(patterns: list[str]) -> list[str]:
    """The names of the mutants that survived their last test (of ``patterns``, if any)."""
    from fnmatch import fnmatch

    from mutmut.mutation.data import SourceFileMutationData
    from mutmut.utils.file_utils import walk_mutatable_files

    names = []
    for path in walk_mutatable_files():
        data = SourceFileMutationData(path=path)
        data.load()
        names += [name for name, code in data.exit_code_by_key.items()
                  if code == 0 and (not patterns or any(fnmatch(name, p) for p in patterns))]
    return sorted(names)


def run(patterns: list[str], max_children: int, survivors: bool = False) -> int:
    os.environ["ECPID_COMPILE"] = "0"  # inherited by mutmut's fork server and every mutant
    _patch_mutmut()
    from mutmut.__main__ import cli

    if survivors:
        patterns = _survivors(patterns)
        if not patterns:
            print("no survivors to test again")
            return report()

    args = ["run", "--max-children", str(max_children), *patterns]
    try:
        cli.main(args=args, prog_name="mutmut", standalone_mode=False)
    except SystemExit as stop:  # mutmut exits on a failed clean run
        if stop.code:
            return int(stop.code)
    return report()


def _equivalents() -> dict[tuple[str, str, str], str]:
    """``(module, function, mutation) -> why`` from the list of equivalent mutants."""
    entries = {}
    for number, line in enumerate(EQUIVALENT.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        # The mutation may hold " | " (numpy's or): the function is the second field, the
        # reason the last.
        fields = line.split(" | ", 2)
        if len(fields) != 3 or " | " not in fields[2]:
            raise SystemExit(f"{EQUIVALENT.name}:{number}: want 'module:line | function | mutation | why', "
                             f"got {line!r}")
        where, function = fields[0].strip(), fields[1].strip()
        mutation, why = (f.strip() for f in fields[2].rsplit(" | ", 1))
        entries[(where.rpartition(":")[0], function, mutation)] = why
    return entries


def _describe(name: str, path: Path, data) -> tuple[str, str, int]:
    """A mutant's function (``Class.method`` or ``function``), its change as
    ``old -> new`` (the changed lines, stripped) and its line in the source."""
    from mutmut.mutation.diff_apply import get_diff_for_mutant
    from mutmut.utils.format_utils import orig_function_and_class_names_from_key

    function, cls = orig_function_and_class_names_from_key(name)
    function = function.rpartition(".")[-1]
    diff = get_diff_for_mutant(name, path=path).splitlines()[2:]
    old = " / ".join(x[1:].strip() for x in diff if x.startswith("-"))
    new = " / ".join(x[1:].strip() for x in diff if x.startswith("+"))
    span = data.source_span_by_key.get(name)
    line = span.start_line if span is not None else 0
    return (f"{cls}.{function}" if cls else function), f"`{old}` -> `{new}`", line


def report() -> int:
    """Counts per module, then every survivor not listed as equivalent; 1 if any."""
    from mutmut.mutation.data import SourceFileMutationData
    from mutmut.stats import status_by_exit_code
    from mutmut.utils.file_utils import walk_mutatable_files

    equivalents = _equivalents()
    used = set()
    unexplained = []
    rows = []
    complete = set()  # modules whose every mutant has a verdict
    for path in sorted(walk_mutatable_files()):
        data = SourceFileMutationData(path=path)
        data.load()
        if not data.exit_code_by_key:
            continue
        counts = Counter()
        for name, code in sorted(data.exit_code_by_key.items()):
            status = status_by_exit_code[code]
            if status in KILLED:
                counts["killed"] += 1
                counts["timeout"] += status == "timeout"
            elif status == "survived":
                function, mutation, line = _describe(name, path, data)
                key = (str(path), function, mutation)
                if key in equivalents:
                    used.add(key)
                    counts["equivalent"] += 1
                else:
                    counts["survived"] += 1
                    unexplained.append(f"{path}:{line} | {function} | {mutation}   [{name}]")
            else:
                counts[status] += 1
        rows.append((str(path), counts))
        if not counts["not checked"]:
            complete.add(str(path))
    columns = ("killed", "survived", "equivalent", "timeout", "no tests", "not checked")
    print(f"{'module':34s}" + "".join(f"{c:>12s}" for c in columns))
    for path, counts in rows:
        print(f"{path:34s}" + "".join(f"{counts[c]:12d}" for c in columns))
    total = sum((c for _, c in rows), Counter())
    print(f"{'total':34s}" + "".join(f"{total[c]:12d}" for c in columns))
    others = {k: v for k, v in total.items() if k not in columns}
    if others:
        print("other verdicts:", ", ".join(f"{k} {v}" for k, v in sorted(others.items())))
    if unexplained:
        print(f"\n{len(unexplained)} survivors not listed in {EQUIVALENT.relative_to(ROOT)} "
              "(module:line | function | mutation   [mutmut name]):")
        print("\n".join(unexplained))
    stale = [k for k in equivalents if k not in used and k[0] in complete]
    if stale:
        print(f"\n{len(stale)} listed equivalents match no surviving mutant (stale entries):")
        print("\n".join(" | ".join(k) for k in stale))
    return 1 if unexplained or stale else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="mutate and test (all core modules, or the mutmut name patterns given)")
    p.add_argument("patterns", nargs="*", help="mutant names or globs, e.g. 'ecpid.sim.loop.*'")
    p.add_argument("--max-children", type=int, default=2, help="mutants tested at once (default 2)")
    p.add_argument("--survivors", action="store_true", help="only the mutants that survived last time")
    sub.add_parser("report", help="counts per module and the survivors not listed as equivalent")
    p = sub.add_parser("show", help="one mutant's diff")
    p.add_argument("name")
    args = parser.parse_args(argv)
    os.chdir(ROOT)  # mutmut reads pyproject.toml and writes mutants/ here
    if args.command == "run":
        return run(args.patterns, args.max_children, args.survivors)
    if args.command == "report":
        return report()
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    print(get_diff_for_mutant(args.name))
    return 0


if __name__ == "__main__":
    sys.exit(main())
