"""Everything under ``docs/`` that a program makes, in one command.

    python benchmarks/regenerate_docs.py [--only reproduce|validation|recordings|captions ...]

Steps, in this order (all by default; ``--only`` is repeatable):

- ``reproduce``: ``ecpid reproduce --out docs/reproduce``, the report and its figures
  (about 3 minutes on 2 cores; stored sweep runs under ``docs/reproduce/sweeps`` are
  reused);
- ``validation``: ``benchmarks/validate_car.py --out docs/validation``, the car against
  CommonRoad (about a minute; the ``test`` extra), then the table in
  ``docs/validation.md`` made equal to ``docs/validation/table.md``;
- ``recordings``: ``benchmarks/screenshot_recordings.py --out docs/recordings``, the
  shipped recordings in the web viewer (a few minutes; the ``browser`` extra and
  Debian's ``chromium``);
- ``captions`` (always last): under each figure of ``README.md`` and ``docs/*.md`` a
  line with the ecpid and MuJoCo versions that made it and the step that makes it again.
  A step run now writes the versions installed now; the reproduction's figures take
  theirs from ``docs/reproduce/report.md``'s "Produced by" line, whoever ran it; other
  captions are left as they are.

Run from the repository root, with the project's environment (``.venv/bin/python``).
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
STEPS = ("reproduce", "validation", "recordings", "captions")
#: Which step makes the figures in each folder of docs/.
FOLDER_STEP = {"reproduce": "reproduce", "validation": "validation", "recordings": "recordings"}
FIGURE = re.compile(r"^!\[[^\]]*\]\((?P<path>[^)\s]+)\)\s*$")
CAPTION = re.compile(r"^\*ecpid (?P<ecpid>\S+), MuJoCo (?P<mujoco>\S+): made by "
                     r"`python benchmarks/regenerate_docs.py --only (?P<step>\w+)`\*$")
PRODUCED = re.compile(r"\(ecpid (?P<ecpid>[^,\s]+), MuJoCo (?P<mujoco>[^)\s]+)\)")


def caption(ecpid: str, mujoco: str, step: str) -> str:
    """The line under a figure."""
    return f"*ecpid {ecpid}, MuJoCo {mujoco}: made by `python benchmarks/regenerate_docs.py --only {step}`*"


def figure_step(page: Path, target: str) -> str | None:
    """The step that makes the figure ``target`` linked from ``page`` (None: not made here)."""
    path = (page.parent / target).resolve()
    try:
        folder = path.relative_to(DOCS).parts[0]
    except ValueError:
        return None
    return FOLDER_STEP.get(folder)


def write_captions(pages, versions: dict[str, tuple[str, str]]) -> list[str]:
    """Put ``caption(...)`` under each figure of ``pages`` whose step has ``versions``
    (step -> (ecpid, MuJoCo)); returns the names of the pages changed."""
    changed = []
    for page in pages:
        lines = page.read_text().splitlines()
        out, i = [], 0
        while i < len(lines):
            out.append(lines[i])
            match = FIGURE.match(lines[i])
            has_caption = i + 1 < len(lines) and CAPTION.match(lines[i + 1])
            step = figure_step(page, match["path"]) if match else None
            if step in versions:
                out.append(caption(*versions[step], step))
                i += 2 if has_caption else 1
            else:
                i += 1
        text = "\n".join(out) + "\n"
        if text != page.read_text():
            page.write_text(text)
            changed.append(page.name)
    return changed


def report_versions(report: Path) -> tuple[str, str] | None:
    """(ecpid, MuJoCo) of the "Produced by" line of the reproduction report."""
    if not report.exists():
        return None
    for line in report.read_text().splitlines():
        if line.startswith("Produced by"):
            match = PRODUCED.search(line)
            if match:
                return match["ecpid"], match["mujoco"]
    return None


def sync_validation_table(page: Path, table: Path) -> bool:
    """Replace the markdown table of ``page`` that starts like ``table`` with ``table``."""
    new = table.read_text().strip().splitlines()
    lines = page.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line == new[0])
    end = start
    while end < len(lines) and lines[end].startswith("|"):
        end += 1
    text = "\n".join(lines[:start] + new + lines[end:]) + "\n"
    if text == page.read_text():
        return False
    page.write_text(text)
    return True


def run(command: list[str]) -> None:
    print("$", " ".join(command), flush=True)
    subprocess.run(command, cwd=ROOT, check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", action="append", choices=STEPS, help="run only this step (repeatable)")
    args = parser.parse_args()
    steps = [s for s in STEPS if args.only is None or s in args.only]
    from ecpid.resources import __version__, mujoco_version  # the versions the steps run with

    now = (__version__, mujoco_version())
    versions: dict[str, tuple[str, str]] = {}
    if "reproduce" in steps:
        run([sys.executable, "-m", "ecpid", "reproduce", "--out", "docs/reproduce"])
    if "validation" in steps:
        run([sys.executable, "benchmarks/validate_car.py", "--out", "docs/validation"])
        if sync_validation_table(DOCS / "validation.md", DOCS / "validation" / "table.md"):
            print("docs/validation.md: table updated")
        versions["validation"] = now
    if "recordings" in steps:
        run([sys.executable, "benchmarks/screenshot_recordings.py", "--out", "docs/recordings"])
        versions["recordings"] = now
    produced = report_versions(DOCS / "reproduce" / "report.md")
    if produced is not None:
        versions["reproduce"] = produced
    changed = write_captions([ROOT / "README.md", *sorted(DOCS.glob("*.md"))], versions)
    print("captions: " + (", ".join(changed) if changed else "up to date"))


if __name__ == "__main__":
    main()
