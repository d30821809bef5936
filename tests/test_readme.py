"""The README's examples run as written."""

import re
from pathlib import Path

import matplotlib

import ecpid

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def _block(after_heading: str) -> str:
    section = README.split(after_heading, 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_traces_plot_example_runs(tmp_path, monkeypatch):
    matplotlib.use("Agg")
    sc = ecpid.load_scenario("pan_tilt_step", overrides={"duration": 1.0})
    ecpid.run(sc, controllers=["pid", "pid_aw"], out=tmp_path / "runs")
    monkeypatch.chdir(tmp_path)
    code = _block("## Every trace as a table")
    namespace: dict = {}
    exec(compile(code.replace("plt.show()", "plt.savefig('step.png')"), "README", "exec"), namespace)
    assert (tmp_path / "step.png").stat().st_size > 0
    assert len(namespace["rows"]) == sc.n_control_steps  # pan rows of the last controller


def test_the_python_api_example_runs():
    code = _block("## Python API")
    namespace: dict = {}
    exec(compile(code, "README", "exec"), namespace)
    assert namespace["res"].metrics["pid"]["pan"]["overshoot_pct"] is not None


def test_the_environments_example_runs():
    namespace: dict = {}
    exec(compile(_block("## Environments and trained policies"), "README", "exec"), namespace)
    assert namespace["info"]["seed"] == 0 and namespace["obs"].shape == (8,)
    assert namespace["dm"].action_spec().shape == (1,)  # the car: the speed is held by pid_aw
