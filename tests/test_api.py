"""The public API: what the package exports, what examples import, what it leaves alone,
and the rules every public callable keeps (python-control's project-wide checks):
unknown keywords are refused by name, docstrings name every parameter (Drake's style).
"""

import ast
import dataclasses
import enum
import functools
import importlib
import inspect
import json
import pkgutil
import re
import subprocess
import sys
import typing
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import drake_fdi

ROOT = Path(__file__).resolve().parent.parent
#: Every module of the package, subpackages' included (``drake_fdi.cli.__main__`` runs
#: the command when imported: it has nothing to export; ``drake_fdi.models`` is the
#: robot descriptions, data mapped from the top-level ``models/`` folder, which
#: ``drake_fdi.__path__`` shows only in a non-editable install such as CI's).
MODULES = sorted(
    m.name
    for m in pkgutil.walk_packages(drake_fdi.__path__, "drake_fdi.")
    if m.name not in ("drake_fdi.cli.__main__", "drake_fdi.models")
)
#: The modules whose names do not start with an underscore, and the package itself.
PUBLIC_MODULES = ["drake_fdi"] + [
    name for name in MODULES if not any(p.startswith("_") for p in name.split(".")[1:])
]


@functools.cache
def public_callables() -> dict:
    """{qualified name: object} of every public function and class of the package (the
    ``__all__`` of each public module, which the package's lazy exports are drawn from)
    and of the public methods of those classes (their own and their drake_fdi bases')."""
    found = {}
    for name in PUBLIC_MODULES:
        module = importlib.import_module(name)
        for attribute in module.__all__:
            obj = getattr(module, attribute)
            if not getattr(obj, "__module__", "").startswith("drake_fdi"):
                continue  # a constant, or a name of another library
            if inspect.isclass(obj):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
                for base in obj.__mro__:  # its own methods and those of drake_fdi bases
                    if not base.__module__.startswith("drake_fdi"):
                        continue
                    for key, member in vars(base).items():
                        if isinstance(member, staticmethod | classmethod):
                            member = member.__func__
                        if not key.startswith("_") and inspect.isfunction(member):
                            found[f"{member.__module__}.{member.__qualname__}"] = member
            elif inspect.isfunction(obj):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return found


def test_every_module_declares_what_it_exports():
    for name in MODULES:
        module = importlib.import_module(name)
        assert hasattr(module, "__all__"), name
        missing = [n for n in module.__all__ if not hasattr(module, n)]
        assert not missing, (name, missing)
        assert len(set(module.__all__)) == len(module.__all__), (name, "a name twice")


def test_no_module_defines_a_name_twice():
    """A second definition silently replaces the first (it hides which one is meant)."""
    for path in sorted((ROOT / "drake_fdi").rglob("*.py")):
        names = []
        for node in ast.parse(path.read_text(encoding="utf-8")).body:
            if isinstance(node, ast.Assign):
                names += [t.id for t in node.targets if isinstance(t, ast.Name)]
            elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                names.append(node.target.id)
            elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                names.append(node.name)
        twice = sorted({n for n in names if names.count(n) > 1})
        assert not twice, (str(path.relative_to(ROOT)), twice)


def text_io_without_encoding(tree) -> list[int]:
    """Lines of ``tree`` that open, read or write text without naming its encoding
    (``open``, ``os.fdopen``, ``Path.open``, ``read_text``, ``write_text``)."""
    lines = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        name = func.id if isinstance(func, ast.Name) else getattr(func, "attr", None)
        on_os = isinstance(func, ast.Attribute) and getattr(func.value, "id", None) == "os"
        if on_os and name == "open":
            continue  # a file descriptor: bytes
        if name not in ("open", "fdopen", "read_text", "write_text"):
            continue
        if name in ("read_text", "write_text"):  # Path's: encoding is 1st, 2nd positional
            if not isinstance(func, ast.Attribute) or len(node.args) > (name == "write_text"):
                continue  # a function of ours, or the encoding given by position
        else:
            position = 0 if isinstance(func, ast.Attribute) and name == "open" else 1
            modes = [k.value for k in node.keywords if k.arg == "mode"]
            modes += [node.args[position]] if len(node.args) > position else []
            mode = modes[0].value if modes and isinstance(modes[0], ast.Constant) else "r"
            if "b" in mode:
                continue
        if not any(k.arg == "encoding" for k in node.keywords):
            lines.append(node.lineno)
    return lines


def test_text_files_are_read_and_written_as_utf8():
    """Not the locale's encoding: what the package writes reads back anywhere."""
    sample = "open(p)\nopen(p, 'rb')\nos.open(p, 0)\np.read_text()\np.open('w')\n"
    sample += "p.write_text(t, encoding='utf-8')\nos.fdopen(fd, 'w')\np.write_text(t)\n"
    sample += "read_text(path, 'scenario')\nfolder.write_text(name, text)\n"
    assert text_io_without_encoding(ast.parse(sample)) == [1, 4, 5, 7, 8]
    found = {}
    for path in sorted((ROOT / "drake_fdi").rglob("*.py")):
        lines = text_io_without_encoding(ast.parse(path.read_text(encoding="utf-8")))
        if lines:
            found[str(path.relative_to(ROOT))] = lines
    assert found == {}


def test_package_exports_blocks_configs_and_entry_points_only():
    for name in drake_fdi.__all__:
        assert getattr(drake_fdi, name) is not None
        assert not name.startswith("_") and not name.isupper(), name  # no paper constants
    for block in (
        "EnergyResidual",
        "FaultIsolator",
        "MonitorConfig",
        "simulate_arm",
        "build_tracking_diagram",
        "Diagnosis",
        "Status",
    ):
        assert block in drake_fdi.__all__
    assert "PAPER_FRICTION" not in dir(drake_fdi) or "PAPER_FRICTION" not in drake_fdi.__all__


def test_the_type_checking_imports_name_the_lazy_exports():
    """What type checkers and IDEs see (the ``TYPE_CHECKING`` block) is what ``__getattr__``
    imports (``_EXPORTS``): the same names from the same modules."""
    tree = ast.parse((ROOT / "drake_fdi" / "__init__.py").read_text())
    (block,) = [
        node
        for node in tree.body
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING"
    ]
    imported = {}
    for node in block.body:
        assert isinstance(node, ast.ImportFrom), ast.unparse(node)
        for alias in node.names:
            assert alias.asname is None and alias.name not in imported, alias.name
            imported[alias.name] = node.module
    assert imported == {k: f"drake_fdi.{v}" for k, v in drake_fdi._EXPORTS.items()}
    assert drake_fdi.__all__ == sorted(drake_fdi._EXPORTS)


def test_every_export_is_its_modules_object():
    for name, module in drake_fdi._EXPORTS.items():
        defining = importlib.import_module(f"drake_fdi.{module}")
        assert name in defining.__all__, (name, module)
        assert getattr(drake_fdi, name) is getattr(defining, name)


#: Names issue 17 found missing from the package (the newer entry points, records and
#: the string/file twins of the loaders).
NEEDED = {
    "loads_campaign",
    "write_metrics",
    "loads_scenario",
    "ExcitationConfig",
    "design_excitation",
    "Excitation",
    "RobotConfig",
    "InverseDynamicsGains",
    "PidGains",
    "MonitorKernel",
    "ThresholdModel",
    "SampledMonitor",
    "MonitorFeed",
    "RunRecord",
    "KernelRun",
}


def test_what_a_user_needs_is_exported():
    assert set(drake_fdi.__all__) >= NEEDED, sorted(NEEDED - set(drake_fdi.__all__))

    # A config is filled from the package: the drake_fdi types its fields take are
    # exported too (a Scenario's trajectory, controller, robot, friction, model, ...).
    def drake_fdi_types(hint):
        found = (
            {hint} if inspect.isclass(hint) and hint.__module__.startswith("drake_fdi") else set()
        )
        for argument in typing.get_args(hint):
            found |= drake_fdi_types(argument)
        return found

    todo = [
        getattr(drake_fdi, n) for n in drake_fdi.__all__ if n.endswith("Config") or n == "Scenario"
    ]
    assert all(dataclasses.is_dataclass(c) for c in todo)
    seen, missing = set(), set()
    while todo:
        config = todo.pop()
        if config in seen or not dataclasses.is_dataclass(config):
            continue
        seen.add(config)
        for hint in typing.get_type_hints(config).values():
            for cls in drake_fdi_types(hint):
                todo.append(cls)
                if cls.__name__ not in drake_fdi.__all__:
                    missing.add(f"{cls.__module__}.{cls.__name__}")
    assert not missing, sorted(missing)
    # A loader comes with its twins: load_x (a file), loads_x (a text), dump_x.
    for name in [n for n in drake_fdi.__all__ if n.startswith("load_")]:
        module = importlib.import_module(f"drake_fdi.{drake_fdi._EXPORTS[name]}")
        for twin in ("loads_", "dump_"):
            other = twin + name.removeprefix("load_")
            assert other not in module.__all__ or other in drake_fdi.__all__, other


@pytest.mark.sim
def test_import_is_light_and_lazy():
    """``import drake_fdi`` (and listing it) loads no Drake; nor do its pure exports."""
    code = (
        "import sys, drake_fdi; dir(drake_fdi)\n"
        "drake_fdi.Diagnosis, drake_fdi.Status, drake_fdi.SimulationResult\n"
        "drake_fdi.make_fault, drake_fdi.CoulombViscousFriction, drake_fdi.compute_metrics\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'pydrake', 'matplotlib'}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"


# --- unknown keywords (python-control's test_kwargs) -----------------------------------


def takes_any_keyword(obj) -> bool:
    """Whether ``obj`` has a ``**kwargs`` parameter (a SimpleNamespace record takes any
    keyword, an exception none)."""
    try:
        signature = inspect.signature(obj)
    except ValueError:  # a class whose constructor is a builtin's
        if issubclass(obj, SimpleNamespace):
            return True
        if issubclass(obj, BaseException):
            return False
        raise
    return any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values())


def _arm_friction():
    from drake_fdi.arm import PAPER_FRICTION

    return PAPER_FRICTION


#: How to call each public callable that takes ``**options``: (plant, tmp_path) ->
#: (args, kwargs) of a valid call; the test adds a keyword it must refuse by name (before
#: any simulation: the fast lane's guard fails a test that advances a Simulator).
KEYWORD_CALLS = {
    "drake_fdi.detection.FaultDetector": lambda plant, tmp: ((), {}),
    "drake_fdi.isolation.FaultIsolator": lambda plant, tmp: (
        (plant, drake_fdi.FaultPatterns(plant, model=_arm_friction())),
        {},
    ),
    "drake_fdi.observer.ObserverDiagnoser": lambda plant, tmp: (
        (drake_fdi.MomentumObserver(plant, _arm_friction()),),
        {},
    ),
    "drake_fdi.faults.make_fault": lambda plant, tmp: (
        ("efficiency",),
        {"actuator": 0, "fraction": 0.1, "start": 1.0},
    ),
    "drake_fdi.experiment.build_arm_diagram": lambda plant, tmp: ((), {}),
    "drake_fdi.experiment.simulate_arm": lambda plant, tmp: ((), {"duration": 0.1}),
}
#: Known defects: the callables that still accept any keyword (strict: when one is fixed
#: the test fails until its entry is removed). None now: write_metrics, the last one,
#: names its options (test_write_metrics_refuses_a_misspelt_option).
KEYWORD_DEFECTS: dict[str, str] = {}
#: The callables whose keywords are data, not options.
FREE_KEYWORDS = {
    "drake_fdi.experiment.ExperimentDiagram.collect": "the keywords are the run's metadata",
    "drake_fdi.kernel.KernelRun": "a record MonitorKernel.run fills (SimpleNamespace)",
    "drake_fdi.kernel.Batch": "a record MonitorKernel.update fills (SimpleNamespace)",
}


def test_every_callable_taking_keywords_is_checked():
    """Each public ``**kwargs`` is called below with a bogus keyword, or listed as data."""
    takers = {name for name, obj in public_callables().items() if takes_any_keyword(obj)}
    assert takers == set(KEYWORD_CALLS) | set(FREE_KEYWORDS), (
        f"new: {sorted(takers - set(KEYWORD_CALLS) - set(FREE_KEYWORDS))}; "
        f"gone: {sorted(set(KEYWORD_CALLS) | set(FREE_KEYWORDS) - takers)}"
    )
    assert set(KEYWORD_DEFECTS) <= set(KEYWORD_CALLS)


@pytest.fixture(scope="module")
def robot_plant():
    from drake_fdi.robot import RobotConfig, robot_plant

    return robot_plant(RobotConfig())


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(
            name,
            marks=pytest.mark.xfail(strict=True, reason=KEYWORD_DEFECTS[name])
            if name in KEYWORD_DEFECTS
            else (),
        )
        for name in sorted(KEYWORD_CALLS)
    ],
)
def test_an_unknown_keyword_is_refused_by_name(name, robot_plant, tmp_path):
    args, kwargs = KEYWORD_CALLS[name](robot_plant, tmp_path)
    function = public_callables()[name]
    with pytest.raises((TypeError, ValueError), match=r"\bbogus_option\b"):
        function(*args, **kwargs, bogus_option=1)


def _add_with_old_keyword(add, value):
    """``add(builder, plant, friction=value, state=, commanded_actuation=)`` on a fresh
    builder holding the arm (the adders' calls of :data:`RENAMED_KEYWORDS`)."""
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    builder = DiagramBuilder()
    plant = drake_fdi.add_two_link_arm(builder)
    command = builder.AddSystem(ConstantVectorSource([0.0, 0.0])).get_output_port()
    state = plant.get_state_output_port()
    return add(builder, plant, friction=value, state=state, commanded_actuation=command)


def _bounds(plant, **keywords):
    """relative_uncertainty_bounds with the arm's friction and both bounds, some of them
    given by their old names in ``keywords``."""
    given = {"model": _arm_friction(), "mass_error_bound": 0.1, "friction_error_bound": 0.2}
    renamed = {"friction": "model", "mass_error": "mass_error_bound"}
    renamed["friction_error"] = "friction_error_bound"
    for old in keywords:
        given.pop(renamed[old])
    return drake_fdi.relative_uncertainty_bounds(plant, **given, **keywords)


#: The keywords renamed in 0.3.0 (issue 17: one name per concept), each with a call that
#: passes the old one: (callable, old, new, call(plant, value of the old keyword)).
RENAMED_KEYWORDS = [
    ("EnergyBalance", "friction", "model", lambda p, v: drake_fdi.EnergyBalance(p, friction=v)),
    (
        "EnergyResidual",
        "friction",
        "model",
        lambda p, v: drake_fdi.EnergyResidual(p, friction=v, window=1.0),
    ),
    (
        "MomentumBalance",
        "friction",
        "model",
        lambda p, v: drake_fdi.MomentumBalance(p, friction=v),
    ),
    (
        "MomentumObserver",
        "friction",
        "model",
        lambda p, v: drake_fdi.MomentumObserver(p, friction=v),
    ),
    (
        "resolve_model",
        "friction",
        "model",
        lambda p, v: drake_fdi.model.resolve_model(p, friction=v, who="test"),
    ),
    (
        "add_energy_monitor",
        "friction",
        "model",
        lambda p, v: _add_with_old_keyword(drake_fdi.add_energy_monitor, v),
    ),
    (
        "add_momentum_observer",
        "friction",
        "model",
        lambda p, v: _add_with_old_keyword(drake_fdi.add_momentum_observer, v),
    ),
    ("relative_uncertainty_bounds", "friction", "model", lambda p, v: _bounds(p, friction=v)),
    (
        "relative_uncertainty_bounds",
        "mass_error",
        "mass_error_bound",
        lambda p, v: _bounds(p, mass_error=0.1),
    ),
    (
        "relative_uncertainty_bounds",
        "friction_error",
        "friction_error_bound",
        lambda p, v: _bounds(p, friction_error=0.2),
    ),
]


@pytest.mark.parametrize(
    "name, old, new, call", RENAMED_KEYWORDS, ids=[f"{n}-{o}" for n, o, *_ in RENAMED_KEYWORDS]
)
def test_a_renamed_keyword_warns_and_still_works(name, old, new, call, arm_plant):
    """The old keyword is accepted for one release with a DrakeFdiDeprecationWarning that
    names the new one; the signature (what help() and the Args rule see) has the new."""
    import drake_fdi.model
    from drake_fdi._deprecation import DrakeFdiDeprecationWarning

    target = getattr(drake_fdi, name, None) or getattr(drake_fdi.model, name)
    parameters = inspect.signature(target).parameters
    assert new in parameters and old not in parameters
    with pytest.warns(DrakeFdiDeprecationWarning, match=rf"{name}\({old}=\).* use {new}=") as seen:
        assert call(arm_plant, _arm_friction()) is not None
    assert all(w.filename == __file__ for w in seen), "the warning points at the caller"


def test_old_and_new_bound_keywords_give_the_same_bounds(arm_plant):
    from drake_fdi._deprecation import DrakeFdiDeprecationWarning

    with pytest.warns(DrakeFdiDeprecationWarning):
        old = _bounds(arm_plant, friction=_arm_friction(), mass_error=0.1, friction_error=0.2)
    new = _bounds(arm_plant)
    q, v = np.array([0.3, -0.4]), np.array([1.0, -2.0])

    def value(bound):  # the gravity bound is traced: an array of constant Expressions
        return np.array([getattr(b, "Evaluate", lambda b=b: b)() for b in np.ravel(bound)])

    for key in ("mass_bound", "gravity_bound", "friction_bound"):
        x = v if key == "friction_bound" else q
        np.testing.assert_array_equal(value(old[key](x)), value(new[key](x)))
        assert value(new[key](x)).min() > 0


def test_experiment_diagram_friction_is_the_joint_friction_block():
    """``ExperimentDiagram.friction`` was the JointFriction block under a friction
    model's name: it is ``joint_friction`` now, and the old name warns for one release."""
    from drake_fdi._deprecation import DrakeFdiDeprecationWarning

    handles = drake_fdi.build_arm_diagram(monitor=False)
    assert isinstance(handles.joint_friction, drake_fdi.JointFriction)
    with pytest.warns(DrakeFdiDeprecationWarning, match=r"use ExperimentDiagram.joint_friction"):
        assert handles.friction is handles.joint_friction


def test_write_metrics_refuses_a_misspelt_option(tmp_path):
    """write_metrics took ``**throughput`` into metrics.json unchecked: a misspelt
    ``wall_time=`` left ``runs_per_minute`` None without a word. Its options are
    keyword-only parameters now (and it left KEYWORD_CALLS: it takes no ``**kwargs``)."""
    from campaign_fakes import SHORT, fake_run

    from drake_fdi.campaign.report import write_metrics

    text = SHORT.format(runs=2)
    records = [fake_run(text, i, "") for i in range(2)]
    with pytest.raises(TypeError, match=r"\bwall_tme\b"):
        write_metrics(records, tmp_path, deadline=1.0, wall_tme=30.0, new_runs=2)
    assert not (tmp_path / "metrics.json").exists()
    metrics = write_metrics(records, tmp_path, deadline=1.0, wall_time=30.0, new_runs=2)
    throughput = json.loads((tmp_path / "metrics.json").read_text())["throughput"]
    assert throughput == metrics["throughput"]
    assert throughput["runs_per_minute"] == 4.0 and "workers" not in throughput
    assert (throughput["wall_time"], throughput["new_runs"]) == (30.0, 2)


def test_examples_and_benchmarks_import_no_private_module():
    for path in [*ROOT.glob("examples/*.py"), *ROOT.glob("benchmarks/*.py")]:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                parts = node.module.split(".")
                assert not any(p.startswith("_") for p in parts[1:]), (path.name, node.module)
                names = [a.name for a in node.names]
                assert not any(n.startswith("_") for n in names), (path.name, names)


@pytest.mark.sim
def test_plotting_leaves_the_matplotlib_backend_alone(tmp_path):
    code = (
        "import matplotlib\nmatplotlib.use('svg')\nimport drake_fdi.plotting\n"
        "import drake_fdi\n"
        f"r = drake_fdi.simulate_arm(duration=0.2)\n"
        f"drake_fdi.plotting.plot_residual(r, r'{tmp_path / 'r.png'}')\n"
        "print(matplotlib.get_backend())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "svg" and (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"


# --- docstrings: Args names every parameter (Drake's style) --------------------------


def documented(doc, headers=("Args:",)) -> set | None:
    """The names a docstring's ``Args:`` section (or another of ``headers``) documents;
    None without one. An entry is ``name: ...``, ``name (type): ...`` or ``a, b: ...``
    (``*args`` and ``**options`` by their names)."""
    lines = inspect.cleandoc(doc or "").splitlines()
    for i, line in enumerate(lines):
        if line.strip() not in headers:
            continue
        indent, entry, names = len(line) - len(line.lstrip()), None, set()
        for text in lines[i + 1 :]:
            depth = len(text) - len(text.lstrip())
            if not text.strip():
                continue
            if depth <= indent:
                break
            entry = depth if entry is None else entry
            match = re.match(r"\s*([\w*][\w*, ]*?)(?: \([^)]*\))?:", text)
            if depth == entry and match:
                names |= {n.strip().lstrip("*") for n in match.group(1).split(",")}
        return names
    return None


def overrides_drake(name: str) -> bool:
    """Whether a public method ``Class.method`` overrides a pydrake base class's (one it
    has, or a ``Do*`` virtual that pydrake's trampolines look up by name)."""
    owner, _, method = name.rpartition(".")
    cls = public_callables().get(owner)
    bases = (
        [] if cls is None else [b for b in cls.__mro__[1:] if b.__module__.startswith("pydrake")]
    )
    return any(hasattr(base, method) for base in bases) or (bool(bases) and method.startswith("Do"))


def parameters_and_docs(name: str, obj):
    """(parameter names, the names its docstrings document or None), or None when the rule
    does not apply: an Enum (its constructor looks a member up), an exception or a
    SimpleNamespace record (no signature of their own), a pydrake override (Drake
    documents the method)."""
    if inspect.isclass(obj):
        if issubclass(obj, enum.Enum | BaseException | SimpleNamespace):
            return None
        headers = ("Args:", "Attributes:") if dataclasses.is_dataclass(obj) else ("Args:",)
        found = [documented(obj.__doc__, headers)]
        if "__init__" in vars(obj):
            found.append(documented(obj.__init__.__doc__, headers))
        found = [d for d in found if d is not None]
        docs = set().union(*found) if found else None
    elif overrides_drake(name):
        return None
    else:
        docs = documented(obj.__doc__)
    params = [p for p in inspect.signature(obj).parameters if p not in ("self", "cls")]
    return params, docs


def undocumented() -> dict:
    """{name: what is missing} over every public callable with parameters."""
    problems = {}
    for name, obj in public_callables().items():
        found = parameters_and_docs(name, obj)
        if found is None or not found[0]:
            continue
        params, docs = found
        if docs is None:
            problems[name] = "no Args section"
        elif missing := [p for p in params if p not in docs]:
            problems[name] = f"Args lacks {missing}"
    return problems


def test_every_public_callable_documents_its_parameters():
    problems = undocumented()
    assert not problems, "\n".join(f"{k}: {v}" for k, v in sorted(problems.items()))


def test_args_sections_name_only_parameters():
    """An Args entry that names no parameter is stale text (a renamed or removed one)."""
    stale = {}
    for name, obj in public_callables().items():
        if inspect.isclass(obj):
            continue  # a class's Args may document its attributes too
        found = parameters_and_docs(name, obj)
        if found and found[1] is not None and (extra := found[1] - set(found[0])):
            stale[name] = sorted(extra)
    assert not stale, stale


def test_the_docstring_parser_reads_google_style_args():
    doc = """Summary.

    Args:
        plant: a plant.
        t, x (N, nx): a log
            over several lines: not an entry.
        **options: more.

    Returns:
        value: not an argument.
    """
    assert documented(doc) == {"plant", "t", "x", "options"}
    assert documented("Summary only.") is None
