"""The package's text is true: the figures it quotes come from somewhere that can be
checked, the modules it calls pure are, its module table names its modules."""

import ast
import json
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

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
COST = re.compile(r"\d\s*(µs|samples/s)|\d\s*× (slower|faster|the wall time)")
#: What makes a quoted cost checkable: the benchmark result it comes from, or the
#: release it was measured with (a design fact: why a choice was made, not a promise).
SOURCE = re.compile(r"benchmarks/results/|drake_fdi 0\.\d")
#: Costs quoted without their source, in modules outside issue 17's docstring pass
#: (edited meanwhile by their owner): (module, the paragraph's first line). Strict both
#: ways: a new one fails the test, and so does one of these once it says its source.
COSTS_WITHOUT_SOURCE = {
    ("kernel.py", 62),
    ("sampled.py", 1),
    ("sampled.py", 43),
    ("sensing.py", 1),
}


def test_quoted_costs_say_where_they_come_from():
    """A timing copied into a docstring goes stale silently (issue 17 found
    "~2e6 samples/s" where the benchmark measured 1.2e6): it must name its benchmark
    result or the release it was measured with."""
    unsourced, quoted = set(), 0
    for path, text in sources().items():
        for line, paragraph in documentation(text):
            if COST.search(paragraph):
                quoted += 1
                if not SOURCE.search(paragraph):
                    unsourced.add((path, line))
    assert quoted >= 5  # the rule has something to check
    new = sorted(unsourced - COSTS_WITHOUT_SOURCE)
    assert not new, f"costs quoted without a benchmark key or a release: {new}"
    fixed = sorted(COSTS_WITHOUT_SOURCE - unsourced)
    assert not fixed, f"sourced now, remove from COSTS_WITHOUT_SOURCE: {fixed}"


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
    public = {m.name for m in pkgutil.iter_modules(drake_fdi.__path__) if m.name[0] != "_"}
    assert table == public, (sorted(public - table), sorted(table - public))
