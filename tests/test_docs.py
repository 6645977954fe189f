"""The package's text is true: the figures its docstrings quote come from somewhere that
can be checked, the modules it calls pure are, its module table names its modules, and
its figures and commands say what the monitor used and concluded."""

import ast
import json
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import drake_fdi

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "drake_fdi"
RESULTS = ROOT / "benchmarks" / "results"


def sources() -> dict[str, str]:
    """{path relative to the package: text} of every module of the package."""
    return {str(p.relative_to(PACKAGE)): p.read_text() for p in sorted(PACKAGE.rglob("*.py"))}


def documentation(text: str) -> list[tuple[int, str]]:
    """(line, paragraph) of a module's documentation: the paragraphs of its module,
    class and function docstrings, and its ``#:`` comment blocks (what Sphinx shows for
    a constant)."""
    out = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            doc = ast.get_docstring(node, clean=True)
            if doc and node.body:
                line = node.body[0].lineno
                out += [(line, p) for p in re.split(r"\n\s*\n", doc)]
    block, start = [], 0
    for number, line in enumerate([*text.splitlines(), ""], 1):
        if line.strip().startswith("#:"):
            start = start or number
            block.append(line.strip()[2:].strip())
        elif block:
            out.append((start, " ".join(block)))
            block, start = [], 0
    return out


#: ``benchmarks/results/NAME.json["key"]["key"]...`` in the package's text.
REFERENCE = re.compile(r"benchmarks/results/([\w.-]+\.json)((?:\[\"[^\"]+\"\])*)")


def test_benchmark_references_name_existing_results():
    """A docstring that points at a measurement names a results file and a key in it
    (a rerun of a benchmark that drops the key fails here: update the text)."""
    found = []
    for path, text in sources().items():
        for match in REFERENCE.finditer(text):
            line = text.count("\n", 0, match.start()) + 1
            found.append(f"{path}:{line}")
            results = RESULTS / match.group(1)
            assert results.is_file(), f"{path}:{line}: no {results.relative_to(ROOT)}"
            value = json.loads(results.read_text())
            for key in re.findall(r"\[\"([^\"]+)\"\]", match.group(2)):
                assert isinstance(value, dict) and key in value, (
                    f"{path}:{line}: {match.group(0)}: no key {key!r}"
                )
                value = value[key]
            assert isinstance(value, int | float), f"{path}:{line}: {match.group(0)} is no number"
    assert len(found) >= 5, found  # the energy, regressor and detection docstrings at least


#: A cost quoted as a number: a time per operation, a rate, a speed-up.
COST = re.compile(r"\d[\d.]*(?:e-?\d+)?\s*(?:µs|samples/s|× (?:slower|faster|the wall time))")
#: What makes a quoted cost checkable: the benchmark result it comes from, or the
#: release it was measured with (a design fact: why a choice was made, not a promise).
SOURCE = re.compile(r"benchmarks/results/|drake_fdi 0\.\d")


def test_quoted_costs_say_where_they_come_from():
    """A timing copied into a docstring goes stale silently (issue 17 found
    "~2e6 samples/s" where the benchmark measured 1.2e6): it must name its benchmark
    result or the release it was measured with."""
    unsourced, quoted = set(), 0
    for path, text in sources().items():
        for _, paragraph in documentation(text):
            costs = [m.group(0) for m in COST.finditer(paragraph)]
            quoted += len(costs)
            if not SOURCE.search(paragraph):
                unsourced |= {(path, cost) for cost in costs}
    assert quoted >= 5  # the rule has something to check
    assert not unsourced, f"costs quoted without a benchmark key or a release: {sorted(unsourced)}"


def test_the_cost_rule_reads_docstrings_and_constant_comments():
    text = "\n".join(
        [
            '"""Fast.',
            "",
            "It takes 3 µs per call.",
            "",
            'It takes 2 µs (``benchmarks/results/x.json["a"]``)."""',
            "#: 5× slower when",
            "#: measured with drake_fdi 0.1.",
            "A = 1",
        ]
    )
    paragraphs = [p for _, p in documentation(text) if COST.search(p)]
    assert [bool(SOURCE.search(p)) for p in paragraphs] == [False, True, True]


def pure_modules() -> list[str]:
    """The modules whose docstring says they need no Drake ("pure", "no Drake")."""
    claims = re.compile(r"\(pure( numpy| Python)?\b|\bPure (numpy|Python)\b|no Drake|without Drake")
    out = []
    for path, text in sources().items():
        doc = ast.get_docstring(ast.parse(text)) or ""
        if claims.search(doc.split("\n\n")[0] + "\n" + doc[:400]):
            out.append("drake_fdi." + path.removesuffix(".py").replace("/", "."))
    return sorted(m.removesuffix(".__init__") for m in out)


def test_the_pure_modules_are_found():
    assert {"drake_fdi.faults", "drake_fdi.friction", "drake_fdi.diagnosis"} <= set(pure_modules())


@pytest.mark.sim
def test_modules_that_say_they_are_pure_import_no_drake():
    modules = pure_modules()
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}:\n"
        "    importlib.import_module(name)\n"
        "    if any(m.split('.')[0] == 'pydrake' for m in sys.modules):\n"
        "        print(name); break\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "", f"{out.stdout.strip()} says it is pure but imports pydrake"


def test_the_module_table_names_every_module():
    """drake_fdi's docstring lists its modules in a table: every public one, no other."""
    table = set(re.findall(r"^``(\w+)``\s", drake_fdi.__doc__, flags=re.M))
    table |= set(re.findall(r";\s*``(\w+)``", drake_fdi.__doc__))  # "...; ``cli`` the ..."
    # ``models`` is data (the robot descriptions), listed only by a non-editable install.
    public = {
        m.name
        for m in pkgutil.iter_modules(drake_fdi.__path__)
        if m.name[0] != "_" and m.name != "models"
    }
    assert not public - table, f"not in drake_fdi's module table: {sorted(public - table)}"
    assert not table - public, f"in the module table, not modules: {sorted(table - public)}"


# --- what the figures and the commands say ---------------------------------------------


@pytest.fixture(scope="module")
def arm_logs(tmp_path_factory):
    """The arm's 6 s log without a simulation (tests/synthetic_logs.py), and the same
    log with a fault from 3 s on: the command logged is 1.1 × what J2's actuator
    delivers (a loss of efficiency, K = 1/11: isolated), or J1's actuator delivers
    2 sin(7t) N m less than commanded (a vibration, outside the default patterns:
    unknown). Also written as .npz files for the commands."""
    from synthetic_logs import arm_log, arm_plant_from_urdf, write_npz

    plant = arm_plant_from_urdf()
    t, x, u = arm_log(plant, duration=6.0)
    after = t >= 3.0
    efficiency, vibration = u.copy(), u.copy()
    efficiency[after, 1] *= 1.1
    vibration[after, 0] += 2.0 * np.sin(7.0 * t[after])
    folder = tmp_path_factory.mktemp("logs")
    logs = {"nominal": u, "efficiency": efficiency, "vibration": vibration}
    files = {name: write_npz(folder / f"{name}.npz", t, x, v) for name, v in logs.items()}
    return plant, t, x, logs, files


def analyzed(arm_logs, name):
    from drake_fdi.arm import PAPER_FRICTION
    from drake_fdi.offline import analyze_log

    plant, t, x, logs, _ = arm_logs
    return analyze_log(plant, t, x, logs[name], model=PAPER_FRICTION.for_plant(plant))


def lines_of(ax) -> dict:
    return {line.get_label(): line for line in ax.get_lines()}


def test_an_unknown_verdict_is_titled_so_and_shows_the_best_fit(arm_logs):
    from drake_fdi.diagnosis import Status
    from drake_fdi.faults import describe_pattern
    from drake_fdi.plotting import plot_isolation

    result = analyzed(arm_logs, "vibration")
    diagnosis = result.diagnosis
    assert diagnosis.status == Status.UNKNOWN and diagnosis.best_fit_faults
    fig = plot_isolation(result, title="Fault isolation (J1-f4)")  # simulate's title
    assert [t.get_text() for t in fig.texts] == [
        f"Fault isolation (J1-f4) — concluded: unknown fault (best fit R² = "
        f"{diagnosis.fit_quality:.3f})"
    ]
    drawn = lines_of(fig.axes[0])
    for label, k in diagnosis.best_fit_faults.items():
        name = f"best fit: {label} ({describe_pattern(label)}), K = {k:.4g}"
        assert np.any(drawn[name].get_ydata() != 0), sorted(drawn)
    assert f"sum of the best fit: R² = {diagnosis.fit_quality:.3f} of the residual" in drawn


def test_an_isolated_verdict_names_what_was_isolated(arm_logs):
    from drake_fdi.plotting import plot_isolation

    result = analyzed(arm_logs, "efficiency")
    assert list(result.diagnosis.isolated_faults) == ["J2-f2"]
    fig = plot_isolation(result)
    assert [t.get_text() for t in fig.texts] == ["Fault isolation — concluded: isolated J2-f2"]
    k = result.diagnosis.isolated_faults["J2-f2"]
    assert f"J2-f2 (J2: loss of efficiency), K = {k:.4g}" in lines_of(fig.axes[0])


def test_analyze_prints_the_threshold_and_draws_the_detection(arm_logs, tmp_path, capsys):
    from drake_fdi.calibration import calibrate_threshold
    from drake_fdi.cli import main
    from drake_fdi.plotting import plot_residual
    from drake_fdi.results import SimulationResult

    plant, t, x, logs, files = arm_logs
    log = str(files["efficiency"])
    assert main(["analyze", log, "--out", str(tmp_path / "default")]) == 0
    assert capsys.readouterr().out.splitlines()[-2] == (
        "threshold: th = 0.02 J (constant, the default: --threshold TH or --calibrate "
        "NOMINAL sets it)"
    )
    assert main(["analyze", log, "--threshold", "0.5", "--out", str(tmp_path / "constant")]) == 0
    assert capsys.readouterr().out.splitlines()[-2] == (
        "threshold: th = 0.5 J (constant, --threshold)"
    )
    nominal = str(files["nominal"])
    argv = ["analyze", log, "--calibrate", nominal, "--out", str(tmp_path / "calibrated")]
    assert main(argv) == 0
    from drake_fdi.arm import PAPER_FRICTION

    band = calibrate_threshold(plant, t, x, logs["nominal"], model=PAPER_FRICTION.for_plant(plant))
    assert capsys.readouterr().out.splitlines()[-2] == (
        f"threshold: calibrated on {nominal}: th = {band.margin:.4g} × max |r_E| "
        f"{band.covered:.4g} J = {band.floor:.4g} J; {band.describe_rate()}"
    )
    assert band.describe_rate().endswith(
        "too little nominal data: the tail rests on 5 degrees of freedom (at least 10: more "
        "or longer calibration runs)"
    )  # one 6 s log: 6 blocks of a window
    # the calibrated band is written for --threshold (and drake-fdi monitor): the same
    # threshold line and verdict from the file
    saved = tmp_path / "calibrated" / "calibration.json"
    assert json.loads(saved.read_text())["floor"] == pytest.approx(band.floor, rel=1e-12)
    argv = ["analyze", log, "--threshold", str(saved), "--out", str(tmp_path / "again")]
    assert main(argv) == 0
    again = capsys.readouterr().out.splitlines()
    assert again[-2].startswith("threshold: --threshold") and again[-2].endswith(
        f"{band.floor:.4g} J; {band.describe_rate()}"
    )
    # residual.png marks the detection, from the saved analysis (a recorded log has no
    # known onset); a result without the signal falls back on its diagnosis.
    result = SimulationResult.load(tmp_path / "calibrated" / "analysis.npz")
    t_d = result.diagnosis.detection_time
    del result.data["detection_time"]
    for ax in plot_residual(result).axes[1:]:
        assert lines_of(ax)[f"detected at {t_d:.3f} s"].get_xdata()[0] == t_d


def test_identify_starts_from_the_prior_and_prints_what_it_found(arm_logs, tmp_path, capsys):
    """The prior is EnergyModel.prior of the flags (its report says so); the command
    prints the report's fit, held-out figures and excitation rank beside the folds."""
    from drake_fdi.cli import main

    out = tmp_path / "model"
    argv = ["identify", str(arm_logs[4]["nominal"]), "--out", str(out)]
    assert main([*argv, "--prior-mass-error", "0.05", "--prior-friction-error", "0.2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    report = json.loads((out / "identification.json").read_text())
    assert report["prior_model"] == {"kind": "prior", "mass_error": 0.05, "friction_error": 0.2}
    fit, prior, heldout = report["fit"], report["prior"], report["heldout"]
    excitation = report["excitation"]
    assert lines[2:5] == [
        f"fit: residual std {fit['std']:.3g} J, max {fit['max']:.3g} J over "
        f"{fit['windows']} windows (prior model: std {prior['std']:.3g} J, max "
        f"{prior['max']:.3g} J)",
        f"held out: residual std {heldout['std']:.3g} J, max {heldout['max']:.3g} J over "
        f"{heldout['windows']} windows (each fold fitted on the other's blocks: what to "
        "expect on new data of this motion)",
        f"excitation: rank {excitation['rank']} of {excitation['parameters']} parameters "
        f"(condition number {excitation['condition_number']:.3g})",
    ]
    assert [line.split(":")[0] for line in lines[5:]] == ["fold 0", "fold 1"]
    assert 0 < excitation["rank"] < excitation["parameters"]  # a planar arm: not all
    assert prior["std"] > 10 * heldout["std"]  # the errors of the prior are found


# --- what the benchmarks record --------------------------------------------------------

BENCHMARKS = ROOT / "benchmarks"


def test_every_benchmark_records_its_environment():
    """Each script's result holds ``**environment()`` (issue 17: results said
    ``"drake": "unknown"``); the benchmarks are too slow to run here, so this reads them."""
    scripts = sorted(p for p in BENCHMARKS.glob("*.py") if not p.name.startswith("_"))
    assert len(scripts) >= 3
    for path in scripts:
        tree = ast.parse(path.read_text())
        imports = [
            node
            for node in ast.walk(tree)
            if isinstance(node, ast.ImportFrom) and node.module == "_environment"
        ]
        spread = [
            value
            for node in ast.walk(tree)
            if isinstance(node, ast.Dict)
            for key, value in zip(node.keys, node.values, strict=True)
            if key is None and isinstance(value, ast.Call) and ast.unparse(value) == "environment()"
        ]
        assert imports and spread, f"{path.name} does not record **environment()"
        assert "unknown" not in path.read_text(), path.name


@pytest.mark.sim  # runs git for the checkout's commit
def test_the_environment_names_the_installed_drake():
    import importlib.util
    from importlib.metadata import version

    spec = importlib.util.spec_from_file_location("_environment", BENCHMARKS / "_environment.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    recorded = module.environment()
    assert recorded["drake"] == version("drake") and recorded["drake"][0].isdigit()
    assert recorded["drake_fdi"] == drake_fdi.__version__
    assert recorded["commit"] is None or re.fullmatch(r"[0-9a-f]{12}\+?", recorded["commit"])
    json.dumps(recorded)  # it goes into the results file as it is
