"""The README's and the docs' examples run as written, and their links lead somewhere."""

import re
from pathlib import Path

import matplotlib
import pytest

import ecpid

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _block(page: str, after_heading: str) -> str:
    section = (ROOT / page).read_text().split(after_heading, 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_traces_plot_example_runs(tmp_path, monkeypatch):
    matplotlib.use("Agg")
    sc = ecpid.load_scenario("pan_tilt_step", overrides={"duration": 1.0})
    ecpid.run(sc, controllers=["pid", "pid_aw"], out=tmp_path / "runs")
    monkeypatch.chdir(tmp_path)
    code = _block("docs/results.md", "## Every trace as a table")
    namespace: dict = {}
    exec(compile(code.replace("plt.show()", "plt.savefig('step.png')"), "docs/results.md", "exec"), namespace)
    assert (tmp_path / "step.png").stat().st_size > 0
    assert len(namespace["rows"]) == sc.n_control_steps  # pan rows of the last controller


def test_the_python_api_example_runs():
    code = _block("README.md", "## Python API")
    namespace: dict = {}
    exec(compile(code, "README", "exec"), namespace)
    assert namespace["res"].metrics["pid"]["pan"]["overshoot_pct"] is not None


def _anchor(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _headings(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    return {_anchor(line.lstrip("#")) for line in text.splitlines() if line.startswith("#")}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_leads_to_a_file_and_heading(page):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://", target):
            continue
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        assert file.exists(), f"{page.name}: link to {target}: no such file"
        if anchor:
            assert anchor in _headings(file), f"{page.name}: link to {target}: no such heading"


def test_the_readme_is_what_a_newcomer_reads_first():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 260
    for page in (ROOT / "docs").glob("*.md"):
        assert f"(docs/{page.name}" in readme, f"the README's map of the docs misses {page.name}"
    # .ci/run runs exactly the README's install-and-test command.
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert f"```bash\n{ci}\n```" in readme


def _regenerate_docs():
    import importlib.util

    spec = importlib.util.spec_from_file_location("regenerate_docs", ROOT / "benchmarks" / "regenerate_docs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_figure_says_the_versions_that_made_it(page):
    docs = _regenerate_docs()
    lines = page.read_text().splitlines()
    for i, line in enumerate(lines):
        match = docs.FIGURE.match(line)
        if match and docs.figure_step(page, match["path"]) is not None:
            caption = docs.CAPTION.match(lines[i + 1]) if i + 1 < len(lines) else None
            assert caption, f"{page.name}: no versions under {line}"
            assert caption["step"] == docs.figure_step(page, match["path"])
    if page.name == "reproduce.md":  # the report's figures: the versions the report says made them
        produced = docs.report_versions(ROOT / "docs" / "reproduce" / "report.md")
        assert docs.caption(*produced, "reproduce") in lines


def test_captions_are_written_once_and_replaced_in_place(tmp_path, monkeypatch):
    docs = _regenerate_docs()
    monkeypatch.setattr(docs, "DOCS", tmp_path)
    page = tmp_path / "page.md"
    page.write_text("# page\n\n![a figure](recordings/a.png)\n\ntext\n")
    assert docs.write_captions([page], {"recordings": ("1.0", "4.1.0")}) == ["page.md"]
    assert page.read_text().splitlines()[3] == docs.caption("1.0", "4.1.0", "recordings")
    docs.write_captions([page], {"recordings": ("1.1", "4.2.0")})
    lines = page.read_text().splitlines()
    assert lines[3] == docs.caption("1.1", "4.2.0", "recordings") and lines[4:] == ["", "text"]
    docs.write_captions([page], {"validation": ("9", "9")})  # another step's versions: left alone
    assert page.read_text().splitlines()[3] == docs.caption("1.1", "4.2.0", "recordings")


def test_the_environments_example_runs():
    namespace: dict = {}
    exec(compile(_block("README.md", "## Environments and trained policies"), "README", "exec"), namespace)
    assert namespace["info"]["seed"] == 0 and namespace["obs"].shape == (8,)
    assert namespace["dm"].action_spec().shape == (1,)  # the car: the speed is held by pid_aw
