"""The documentation is true today: README.md and every page of docs/.

- Every ```python block compiles and names only what drake_fdi has (imports, attributes,
  keyword and positional arguments), and every block that is not marked
  ``<!-- not executed: reason -->`` on the line before it runs, in a scratch folder, and
  prints what its comments say it prints (the comment lines right after a ``print``).
- Every ```yaml block is a Scenario that loads.
- Every ``drake-fdi SUBCOMMAND`` in a code block, a ``$``-prompted transcript or an inline
  code span names a subcommand whose ``--help`` exits 0 and lists each flag used.
- Every relative link points to an existing file (and heading), every quoted
  ``benchmarks/results/*.json["key"]`` exists, every cost a page quotes says where it
  comes from, the README's test command is the one CI runs, and the layout and the
  block tables name what the package has.
"""

import ast
import contextlib
import dataclasses
import importlib
import importlib.util
import inspect
import io
import json
import math
import re
import typing
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]
RESULTS = ROOT / "benchmarks" / "results"

#: The marker that exempts a python block from running, with the reason.
NOT_EXECUTED = re.compile(r"^\s*<!--\s*not executed:(?P<reason>.*?)-->\s*$")
FENCE = re.compile(r"^(?P<indent>\s*)```(?P<lang>[\w+-]*)\s*$")


@dataclass(frozen=True)
class Block:
    page: Path
    line: int  # of the opening fence, 1-based
    lang: str
    code: str
    not_executed: str | None  # the reason given, or None

    @property
    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def fenced_blocks(page: Path) -> list[Block]:
    """The fenced code blocks of a markdown page, in order."""
    lines = page.read_text().splitlines()
    blocks, i = [], 0
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match:
            i += 1
            continue
        indent, start = len(match.group("indent")), i
        body = []
        i += 1
        while i < len(lines) and lines[i].strip() != "```":
            body.append(lines[i][indent:] if lines[i][:indent].strip() == "" else lines[i])
            i += 1
        before = next((lines[j] for j in range(start - 1, -1, -1) if lines[j].strip()), "")
        marker = NOT_EXECUTED.match(before)
        blocks.append(
            Block(
                page,
                start + 1,
                match.group("lang"),
                "\n".join(body) + "\n",
                marker.group("reason").strip() if marker else None,
            )
        )
        i += 1
    return blocks


BLOCKS = [block for page in PAGES for block in fenced_blocks(page)]
PYTHON = [block for block in BLOCKS if block.lang == "python"]
EXECUTED = [block for block in PYTHON if block.not_executed is None]
#: A block that simulates is a ``sim`` test (tests/conftest.py fails it otherwise).
SIMULATES = re.compile(r"AdvanceTo|simulate|run_campaign|Simulator\(")


def test_the_pages_have_blocks_to_check():
    assert len(PYTHON) >= 8 and len(EXECUTED) >= 4
    assert {block.page.name for block in EXECUTED} >= {"README.md", "observer.md", "paper.md"}


def test_a_block_not_executed_says_why():
    """The marker needs a reason, and stands right before a python block."""
    for page in PAGES:
        text = page.read_text().splitlines()
        marked = {block.line for block in fenced_blocks(page) if block.not_executed is not None}
        for number, line in enumerate(text, 1):
            if "not executed" in line and "<!--" in line:
                match = NOT_EXECUTED.match(line)
                assert match and match.group("reason").strip(), (
                    f"{page.name}:{number}: write <!-- not executed: the reason -->"
                )
                following = next(
                    (n for n in range(number + 1, len(text) + 1) if text[n - 1].strip()), None
                )
                assert following in marked, f"{page.name}:{number}: no python block follows"
    for block in PYTHON:
        if block.not_executed is not None:
            assert len(block.not_executed) >= 10, f"{block.where}: say why it does not run"


# --- python blocks: what they name exists --------------------------------------------


def _hinted_class(owner, name: str) -> type | None:
    """The class ``owner``'s annotation ``name`` names (a function's "return", a
    dataclass's field), or None (no hint, a union, a string it cannot resolve)."""
    try:
        hint = typing.get_type_hints(owner).get(name)
    except Exception:
        return None
    return hint if isinstance(hint, type) else None


def _has_attribute(cls, name) -> bool:
    if hasattr(cls, name):
        return True
    if dataclasses.is_dataclass(cls) and name in {f.name for f in dataclasses.fields(cls)}:
        return True
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return True  # a compiled class may add attributes at run time: accept
    return re.search(rf"self\.{re.escape(name)}\s*[:=]", source) is not None


class ApiChecker(ast.NodeVisitor):
    """Checks a block's use of drake_fdi (and of what it imports) without running it:
    imports resolve; ``drake_fdi.x`` is an export or a submodule the block imported;
    attributes of modules, classes and instances of known classes exist; calls of known
    callables bind to their signatures."""

    def __init__(self):
        self.names: dict[str, object] = {}  # name -> module, class, function, or instance
        self.instances: dict[str, type] = {}
        self.imported: set[str] = set()  # modules the block imports explicitly
        self.problems: list[str] = []

    def problem(self, node, text):
        self.problems.append(f"line {getattr(node, 'lineno', '?')}: {text}")

    # imports
    def visit_Import(self, node):
        for alias in node.names:
            try:
                module = importlib.import_module(alias.name)
            except Exception as e:
                self.problem(node, f"import {alias.name}: {e}")
                continue
            parts = alias.name.split(".")
            self.imported |= {".".join(parts[: i + 1]) for i in range(len(parts))}
            if alias.asname:
                self.names[alias.asname] = module
            else:
                self.names[parts[0]] = importlib.import_module(parts[0])

    def visit_ImportFrom(self, node):
        try:
            module = importlib.import_module(node.module)
        except Exception as e:
            self.problem(node, f"from {node.module} import ...: {e}")
            return
        self.imported.add(node.module)
        for alias in node.names:
            try:
                value = getattr(module, alias.name)
            except AttributeError:
                spec = importlib.util.find_spec(f"{node.module}.{alias.name}")
                if spec is None:
                    self.problem(node, f"{node.module} has no {alias.name}")
                    continue
                value = importlib.import_module(f"{node.module}.{alias.name}")
            self.names[alias.asname or alias.name] = value

    # names bound to instances of a known class
    def visit_Assign(self, node):
        self.generic_visit(node)
        if len(node.targets) != 1 or not isinstance(node.targets[0], ast.Name):
            return
        name = node.targets[0].id
        self.names.pop(name, None)
        self.instances.pop(name, None)
        if isinstance(node.value, ast.Call):
            callee = self.resolve(node.value.func, report=False)
            if isinstance(callee, _Bound):
                callee = callee.function
            if isinstance(callee, type):
                self.instances[name] = callee
            elif callable(callee) and (cls := _hinted_class(callee, "return")) is not None:
                self.instances[name] = cls

    def resolve(self, node, *, report=True):
        """The object an expression names, or None when the checker cannot tell."""
        if isinstance(node, ast.Name):
            if node.id in self.names:
                return self.names[node.id]
            if node.id in self.instances:
                return _Instance(self.instances[node.id])
            return None
        if isinstance(node, ast.Attribute):
            owner = self.resolve(node.value, report=report)
            if owner is None:
                return None
            return self.attribute(node, owner, node.attr, report=report)
        return None

    def attribute(self, node, owner, name, *, report):
        if isinstance(owner, _Instance):
            cls = owner.cls
            if not _has_attribute(cls, name):
                if report:
                    self.problem(node, f"{cls.__name__} instances have no attribute {name!r}")
                return None
            field = _hinted_class(cls, name) if dataclasses.is_dataclass(cls) else None
            if field is not None:
                return _Instance(field)
            value = getattr(cls, name, None)
            if not callable(value):
                return None
            static = inspect.getattr_static(cls, name, None)
            plain = not isinstance(static, staticmethod | classmethod)
            return _Bound(value, plain and inspect.isfunction(value))
        if inspect.ismodule(owner):
            full = f"{owner.__name__}.{name}"
            is_submodule = hasattr(owner, "__path__") and importlib.util.find_spec(full)
            if (
                is_submodule
                and owner.__name__.split(".")[0] == "drake_fdi"
                and full not in self.imported
                and name not in getattr(owner, "__all__", ())
            ):
                if report:
                    self.problem(node, f"{full} is a module the block does not import")
                return None
            try:
                return getattr(owner, name)
            except AttributeError:
                if is_submodule:
                    return importlib.import_module(full)
                if report:
                    self.problem(node, f"{owner.__name__} has no attribute {name!r}")
                return None
        if isinstance(owner, type):
            if not hasattr(owner, name):
                if report:
                    self.problem(node, f"{owner.__name__} has no attribute {name!r}")
                return None
            return getattr(owner, name)
        return None

    def visit_Attribute(self, node):
        self.resolve(node)
        inner = node.value
        while isinstance(inner, ast.Attribute):
            inner = inner.value
        if not isinstance(inner, ast.Name):
            self.visit(inner)

    def visit_Call(self, node):
        self.generic_visit(node)
        callee = self.resolve(node.func, report=False)
        if callee is None or not callable(callee):
            return
        if any(isinstance(a, ast.Starred) for a in node.args) or any(
            k.arg is None for k in node.keywords
        ):
            return
        bound = isinstance(callee, _Bound) and callee.takes_self
        function = callee.function if isinstance(callee, _Bound) else callee
        try:
            signature = inspect.signature(function)
        except (TypeError, ValueError):
            return  # compiled (pydrake): no signature to check
        args = [None] * (len(node.args) + bound)
        try:
            signature.bind(*args, **{k.arg: None for k in node.keywords})
        except TypeError as e:
            name = getattr(function, "__qualname__", repr(function))
            self.problem(node, f"{name}{signature}: {e}")


@dataclass(frozen=True)
class _Instance:
    cls: type


@dataclass(frozen=True)
class _Bound:
    """A method of an instance: ``takes_self`` when the call passes the instance."""

    function: object
    takes_self: bool = True

    def __call__(self, *args, **kwargs):  # callable() says yes; never called
        raise NotImplementedError


def api_problems(code: str) -> list[str]:
    checker = ApiChecker()
    checker.visit(ast.parse(code))
    return checker.problems


def test_the_api_check_finds_stale_code():
    """What went stale before: a removed keyword, a module used without its import, a
    name that moved, a method that is not there, a wrong positional count."""
    stale = {
        "import drake_fdi\ndrake_fdi.ObserverConfig(threshold=0.05, horizon=1.0)": "horizon",
        'import drake_fdi\ndrake_fdi.logs.plant_from_urdf("x.urdf")': "does not import",
        "from drake_fdi.campaign import simulate_many": "no simulate_many",
        "import drake_fdi\nc = drake_fdi.MonitorConfig()\nc.isolator.horizn = 1.0": "horizn",
        "import drake_fdi\nm = drake_fdi.EnergyModel.prior(1, 2, 3)": "positional",
        "import drake_fdi\nc = drake_fdi.MonitorConfig()\nc.nothing()": "nothing",
    }
    for code, expected in stale.items():
        problems = api_problems(code)
        assert problems and expected in " ".join(problems), (code, problems)
    fine = (
        "import drake_fdi\nfrom drake_fdi.logs import plant_from_urdf\n"
        "c = drake_fdi.MonitorConfig(window=0.5)\nc.isolator.horizon = 1.0\n"
        "drake_fdi.ObserverConfig(threshold=0.05)\nimport drake_fdi.paper\n"
        "drake_fdi.paper.PAPER_HORIZON\n"
    )
    assert api_problems(fine) == []


@pytest.mark.parametrize("block", PYTHON, ids=[b.where for b in PYTHON])
def test_python_block_names_the_current_api(block):
    compile(block.code, block.where, "exec")
    problems = api_problems(block.code)
    assert not problems, f"{block.where}: " + "; ".join(problems)


# --- python blocks: they run and print what they say ----------------------------------

#: A number in printed text (not the digit of a name such as J2-f1).
NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?(?![\w])")


def documented_output(code: str) -> list[str]:
    """The comment lines right after each top-level ``print(...)`` statement."""
    lines = code.splitlines()
    out = []
    for node in ast.parse(code).body:
        call = node.value if isinstance(node, ast.Expr) else None
        if not (isinstance(call, ast.Call) and getattr(call.func, "id", None) == "print"):
            continue
        for line in lines[node.end_lineno :]:
            if not line.startswith("#"):
                break
            out.append(line[1:].strip())
    return out


def same_output(printed: str, documented: str) -> bool:
    """The same words, and numbers within 1 % (a detection time, a magnitude as shown)."""
    a, b = (re.sub(r"\[ ", "[", " ".join(s.split())) for s in (printed, documented))
    if a == b:
        return True
    if NUMBER.sub("#", a) != NUMBER.sub("#", b):
        return False
    for x, y in zip(NUMBER.findall(a), NUMBER.findall(b), strict=True):
        x, y = float(x), float(y)
        if not math.isclose(x, y, rel_tol=1e-2, abs_tol=1e-9):
            return False
    return True


def test_documented_output_is_compared_to_what_prints():
    code = "print(1)\n# fault at 3.5559 s; J2-f2 K = 0.05\nx = 1\nprint(2)\n# [0.   0.05]\n"
    assert documented_output(code) == ["fault at 3.5559 s; J2-f2 K = 0.05", "[0.   0.05]"]
    assert same_output("fault at 3.5561 s; J2-f2 K = 0.05", "fault at 3.5559 s; J2-f2 K = 0.05")
    assert same_output("[ 0.  -0.   0.05]", "[0. 0. 0.05]")
    assert not same_output("fault at 3.0026 s", "fault at 3.0563 s")  # 1.8 % off
    assert not same_output("isolated: J1-f1", "isolated: J2-f1")


def run_block(block: Block) -> str:
    """Runs a block as a fresh script in the current folder; returns what it printed."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block.code, block.where, "exec"), {"__name__": "__docs__"})
    return out.getvalue()


def _execution_params() -> list:
    return [
        pytest.param(
            block, id=block.where, marks=[pytest.mark.sim] if SIMULATES.search(block.code) else []
        )
        for block in EXECUTED
    ]


@pytest.mark.parametrize("block", _execution_params())
def test_python_block_runs_and_prints_what_it_says(block, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # what a block writes stays in the scratch folder
    printed = run_block(block).strip().splitlines()
    documented = documented_output(block.code)
    if not documented:
        return
    assert len(printed) == len(documented), (block.where, printed, documented)
    for got, said in zip(printed, documented, strict=True):
        assert same_output(got, said), f"{block.where}: prints\n  {got}\nthe page says\n  {said}"


# --- yaml blocks -----------------------------------------------------------------------


def test_yaml_blocks_are_scenarios_that_load(tmp_path):
    """A ```yaml block is a Scenario; the files it names (``model.json``) are given a
    stand-in (the arm's prior model) beside it."""
    from conftest import make_arm_plant

    import drake_fdi
    from drake_fdi.arm import PAPER_FRICTION

    plant = make_arm_plant()
    drake_fdi.EnergyModel.prior(plant, PAPER_FRICTION.for_plant(plant)).save(
        tmp_path / "model.json"
    )
    blocks = [block for block in BLOCKS if block.lang == "yaml"]
    assert blocks
    for block in blocks:
        scenario = drake_fdi.loads_scenario(block.code, directory=tmp_path)
        scenario.validate()


# --- drake-fdi commands ----------------------------------------------------------------

#: An inline code span (it may wrap onto the next line, not across a blank one).
INLINE_CODE = re.compile(r"(?<!`)`((?:[^`\n]|\n(?!\s*\n))+)`(?!`)")
FLAG = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


def shell_commands(block: Block) -> list[str]:
    """The ``drake-fdi ...`` commands of a block: every command of a bash block, the
    ``$``-prompted lines and synopsis lines of other blocks."""
    text = re.sub(r"\\\n\s*", " ", block.code)  # continuation lines
    out = []
    for line in text.splitlines():
        line = line.strip()
        if block.lang in ("bash", "sh", "shell"):
            line = line.removeprefix("$ ")
        elif line.startswith("$ "):
            line = line[2:]
        elif not line.startswith("drake-fdi "):
            continue
        line = re.sub(r"(^|\s)#.*", "", line)  # a comment
        for part in re.split(r"&&|\|\|?|;", line):
            part = part.strip()
            if part.startswith("drake-fdi"):
                out.append(part)
    return out


def indented_commands(page: Path) -> list[str]:
    """``drake-fdi`` lines of the indented (4-space) code blocks of a page."""
    text = page.read_text()
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"\\\n\s*", " ", text)
    out = []
    for line in text.splitlines():
        if line.startswith("    "):
            line = line.strip().removeprefix("$ ")
            if line.startswith("drake-fdi "):
                out.append(line)
    return out


def all_commands() -> list[tuple[str, str]]:
    """(where, command) of every drake-fdi command the pages show."""
    out = []
    for block in BLOCKS:
        out += [(block.where, command) for command in shell_commands(block)]
    for page in PAGES:
        name = page.relative_to(ROOT)
        out += [(f"{name}", command) for command in indented_commands(page)]
        prose = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
        for span in map(" ".join, map(str.split, INLINE_CODE.findall(prose))):
            if span.startswith("drake-fdi ") and not span.startswith("drake-fdi: "):
                out.append((f"{name} (inline)", span))
    return out


def help_of(arguments: list[str]) -> str:
    """What ``drake-fdi ARGUMENTS --help`` prints; fails unless it exits 0."""
    from drake_fdi.cli import main

    out, errors = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(errors):
        try:
            status = main([*arguments, "--help"])  # an error: the status, without exiting
        except SystemExit as e:  # --help exits
            status = e.code
    command = " ".join(["drake-fdi", *arguments, "--help"])
    assert status == 0, f"{command} exits {status}: {errors.getvalue().strip()}"
    return out.getvalue()


def test_the_pages_show_commands():
    commands = [command for _, command in all_commands()]
    subcommands = {command.split()[1] for command in commands if len(command.split()) > 1}
    assert {"simulate", "paper", "identify", "analyze", "campaign", "play", "monitor"} <= (
        subcommands
    )


def test_every_command_names_a_subcommand_and_flags_it_has():
    helps, wrong = {}, []
    for where, command in all_commands():
        words = command.split()
        if len(words) < 2 or words[1].startswith("-"):
            flags = FLAG.findall(command)
            text = helps.setdefault("", help_of([]))
            wrong += [f"{where}: {command}: {f}" for f in flags if not _lists(text, f)]
            continue
        sub = words[1]
        if sub.isupper():  # a placeholder: drake-fdi SUBCOMMAND --help
            continue
        if sub not in helps:
            try:
                helps[sub] = help_of([sub])
            except AssertionError as e:
                wrong.append(f"{where}: {command}: no subcommand {sub!r} ({e})")
                helps[sub] = None
                continue
        if helps[sub] is None:
            continue
        wrong += [
            f"{where}: {command}: drake-fdi {sub} has no {flag}"
            for flag in FLAG.findall(" ".join(words[2:]))
            if not _lists(helps[sub], flag)
        ]
    assert not wrong, "\n".join(wrong)


def _lists(help_text: str, flag: str) -> bool:
    return flag == "--help" or re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", help_text)


def test_the_command_check_catches_a_stale_flag():
    block = Block(
        ROOT / "README.md", 1, "bash", "drake-fdi simulate --no-such-flag --out x\n", None
    )
    (command,) = shell_commands(block)
    assert not _lists(help_of(["simulate"]), FLAG.findall(command)[0])
    assert _lists(help_of(["simulate"]), "--out")


def test_the_readme_runs_the_test_command_ci_runs():
    """.ci/run runs "the README's test command, verbatim": the second command of the
    Quick start's first bash block."""
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    marker = next(i for i, line in enumerate(ci) if "the README's test command, verbatim" in line)
    command = ci[marker + 1].strip()
    readme = (ROOT / "README.md").read_text()
    quick_start = readme[readme.index("## Quick start") :]
    quick_start = quick_start[: quick_start.index("\n## ", 1)]
    first = next(
        b
        for b in fenced_blocks(ROOT / "README.md")
        if b.lang == "bash" and b.code.strip() in quick_start
    )
    assert first.code.strip().splitlines()[1] == command, (first.code, command)
    assert '`pytest -m "not sim"`' in readme or 'pytest -m "not sim"' in quick_start


# --- links, figures and quoted sources -------------------------------------------------

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def slug(heading: str) -> str:
    """GitHub's anchor of a heading."""
    text = re.sub(r"[`*_]", "", heading.strip().lower())
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {slug(m) for m in re.findall(r"^#{1,6}\s+(.*)$", text, flags=re.M)}


def test_every_relative_link_points_to_a_file_and_heading():
    broken, checked = [], 0
    for page in PAGES:
        text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
        for target in LINK.findall(text):
            if re.match(r"[a-z]+:", target):
                continue  # https://, mailto:
            path, _, anchor = target.partition("#")
            resolved = (page.parent / path).resolve() if path else page
            checked += 1
            if not resolved.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target} (no {resolved})")
            elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
                broken.append(f"{page.relative_to(ROOT)}: {target} (no heading #{anchor})")
    assert checked >= 30
    assert not broken, "\n".join(broken)


def test_the_readme_links_every_docs_page():
    readme = (ROOT / "README.md").read_text()
    next_steps = readme[readme.index("## Where to go next") :]
    linked = {Path(t.partition("#")[0]).name for t in LINK.findall(next_steps)}
    pages = {p.name for p in DOCS.glob("*.md")}
    assert pages <= linked, f"not in the README's next steps: {sorted(pages - linked)}"
    assert "your_robot.md" in linked


def test_every_figure_is_shown_somewhere():
    shown = set()
    for page in PAGES:
        for target in LINK.findall(page.read_text()):
            shown.add((page.parent / target.partition("#")[0]).resolve())
        shown |= {(ROOT / m).resolve() for m in re.findall(r"docs/[\w-]+\.png", page.read_text())}
    unused = [p.name for p in sorted(DOCS.glob("*.png")) if p.resolve() not in shown]
    assert not unused, f"figures no page shows: {unused}"


REFERENCE = re.compile(r"benchmarks/results/([\w.-]+\.json)((?:\[\"[^\"]+\"\])*)")
#: ``["key"]...`` on its own, in a section that names one results file.
KEYS = re.compile(r"(?<![\w/])((?:\[\"[^\"]+\"\])+)")
#: A number quoted right before its key: ``1.81× as fast (`["campaign_speedup"]`)``.
QUOTED = re.compile(
    r"(?<![\w.])(?P<number>\d[\d.]*(?:e[-+]?\d+)?)(?![\d-])[^\d`|]{0,60}?"
    r"\(`(?:benchmarks/results/[\w.-]+\.json)?(?P<keys>(?:\[\"[^\"]+\"\])+)`"
)


def sections(page: Path) -> list[str]:
    return re.split(r"^#{1,6} ", page.read_text(), flags=re.M)


def _value(data, keys: str, where: str):
    value = data
    for key in re.findall(r"\[\"([^\"]+)\"\]", keys):
        assert isinstance(value, dict) and key in value, f"{where}: no key {key!r}"
        value = value[key]
    return value


def agrees(quoted: str, value: float) -> bool:
    """``quoted`` is ``value`` rounded as written (1.81 for 1.809, 2.7e5 for 272131)."""
    mantissa, _, exponent = quoted.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    step = 10.0 ** (int(exponent or 0) - decimals)
    return abs(float(quoted) - value) <= 0.5 * step * (1 + 1e-9)


def quoted_tables(section: str):
    """(key, column keys, the cell) of the tables whose header names a key per column,
    such as ``median wall time (`["median_s"]`)``, with a ``key`` column."""
    rows = [line for line in section.splitlines() if line.startswith("|")]
    if len(rows) < 3:
        return
    header = [c.strip() for c in rows[0].strip("|").split("|")]
    if "key" not in header:
        return
    key_column = header.index("key")
    columns = {i: KEYS.findall(h) for i, h in enumerate(header)}
    for row in rows[2:]:
        cells = [c.strip() for c in row.strip("|").split("|")]
        name = cells[key_column].strip("`")
        for i, keys in columns.items():
            if keys:
                yield f'{keys[0]}["{name}"]', cells[i]


def test_quoted_benchmark_numbers_are_the_results():
    """``benchmarks/results/NAME.json["key"]...`` names a value of that file, and so does
    a bare ``["key"]...`` in a section that names one results file; a number quoted
    right before its key, or in a table column keyed so, is that value as rounded. A
    rerun of a benchmark that changes its numbers fails here: update the page."""
    checked, wrong = 0, []
    for page in PAGES:
        for section in sections(page):
            files = set(REFERENCE.findall(section))
            for name, keys in files:
                path = RESULTS / name
                assert path.is_file(), f"{page.name}: no {path.relative_to(ROOT)}"
                if keys:
                    _value(json.loads(path.read_text()), keys, f"{page.name}: {name}{keys}")
                    checked += 1
            names = {name for name, _ in files}
            if len(names) != 1:
                continue
            data = json.loads((RESULTS / names.pop()).read_text())
            for keys in KEYS.findall(REFERENCE.sub("", section)):
                _value(data, keys, f"{page.name}: {keys}")
                checked += 1
            quoted = [(m.group("keys"), m.group("number")) for m in QUOTED.finditer(section)]
            for keys, cell in quoted_tables(section):
                quoted.append((keys, NUMBER.findall(cell)[0]))
            for keys, number in quoted:
                value = _value(data, keys, f"{page.name}: {keys}")
                checked += 1
                if isinstance(value, dict):
                    continue  # a table of values: the number is one of them
                if not (isinstance(value, int | float) and agrees(number, value)):
                    wrong.append(f"{page.name}: {number} quoted for {keys}, the file has {value}")
    assert checked >= 20
    assert not wrong, "\n".join(wrong)


def test_quoted_numbers_are_compared_as_rounded():
    assert agrees("1.81", 1.8093) and agrees("2.7e5", 272131.7) and agrees("18", 18.03)
    assert not agrees("22.0", 22.239) and not agrees("1.3e6", 1.36e6)
    section = 'ran 1.81× as fast (`["campaign_speedup"]`) on the 9-dof arm (`["x"]`)'
    found = [(m.group("number"), m.group("keys")) for m in QUOTED.finditer(section)]
    assert found == [("1.81", '["campaign_speedup"]')]


#: A cost quoted as a number: a time per operation, a rate, a speed-up, a wall time.
COST = re.compile(
    r"\d[\d.]*(?:e-?\d+)?\s*(?:µs|samples/s|× (?:slower|faster|as fast|the wall time)"
    r"|s of (?:wall time|CPU)|× faster than real time)"
)
#: What makes it checkable: a benchmark result, a release, or a page that measured it.
SOURCE = re.compile(r"benchmarks/results/|drake_fdi\s+0\.\d")
#: Costs quoted without their source, in pages owned by their own work (the live
#: monitor's): (page, the cost as quoted). Strict both ways: a new one fails the test,
#: and so does one of these once it says its source.
COSTS_WITHOUT_SOURCE = {
    ("live.md", "7× slower"),  # Limits: a Python thread beside HandleSubscriptions
    ("live.md", "115\nµs"),  # Speed: a sample's time at 1 kHz, measured in a tight loop
    ("live.md", "53 µs"),
    ("live.md", "600 µs"),
    ("live.md", "10 µs"),  # what a scalar path would leave (an estimate)
}


def paragraphs(page: Path) -> list[str]:
    """The page's paragraphs; a code block is one paragraph (its blank lines kept)."""
    text, out = page.read_text(), []
    for i, part in enumerate(re.split(r"(```.*?```)", text, flags=re.S)):
        out += [part] if i % 2 else [p for p in re.split(r"\n\s*\n", part) if p.strip()]
    return out


def test_quoted_costs_say_where_they_come_from():
    """A cost is sourced in its paragraph; a table's or a list's may be in the paragraph
    that introduces it."""
    unsourced, quoted = set(), 0
    for page in PAGES:
        before = ""
        for paragraph in paragraphs(page):
            costs = COST.findall(paragraph)
            quoted += len(costs)
            introduced = paragraph.lstrip().startswith(("|", "- ", "* ")) and SOURCE.search(before)
            if costs and not (SOURCE.search(paragraph) or introduced):
                unsourced |= {(page.name, cost) for cost in costs}
            if not paragraph.lstrip().startswith(("|", "- ", "* ")):
                before = paragraph
    assert quoted >= 10
    new = sorted(unsourced - COSTS_WITHOUT_SOURCE)
    assert not new, f"costs quoted without a benchmark key or a release: {new}"
    fixed = sorted(COSTS_WITHOUT_SOURCE - unsourced)
    assert not fixed, f"sourced now, remove from COSTS_WITHOUT_SOURCE: {fixed}"


# --- what the pages say the package has ------------------------------------------------


def test_dotted_names_in_the_text_exist():
    """``drake_fdi.module.Name`` in prose resolves (the old names of the upgrade tables'
    first column excepted)."""
    missing = []
    for page in PAGES:
        text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
        if page.name == "upgrading.md":  # only what to write now: the last column
            text = "\n".join(
                line.rsplit("|", 2)[-2] for line in text.splitlines() if line.startswith("|")
            )
        for span in map(" ".join, map(str.split, INLINE_CODE.findall(text))):
            for name in re.findall(r"\bdrake_fdi(?:\.\w+)+", span):
                if not _importable(name):
                    missing.append(f"{page.name}: {name}")
    assert not missing, missing


def _importable(dotted: str) -> bool:
    parts = dotted.split(".")
    for split in range(len(parts), 0, -1):
        try:
            value = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for attribute in parts[split:]:
            if not hasattr(value, attribute):
                return False
            value = getattr(value, attribute)
        return True
    return False


def test_the_layout_names_every_module():
    layout = (DOCS / "layout.md").read_text()
    package = ROOT / "drake_fdi"
    modules = {p.name for p in package.glob("*.py") if p.name != "__init__.py"}
    modules |= {f"{p.name}/" for p in package.iterdir() if (p / "__init__.py").is_file()}
    missing = sorted(m for m in modules if not re.search(rf"(?<![\w/]){re.escape(m)}", layout))
    assert not missing, f"docs/layout.md does not name {missing}"
    examples = {p.name for p in (ROOT / "examples").glob("*.py")}
    benchmarks = {p.name for p in (ROOT / "benchmarks").glob("[!_]*.py")}
    assert not {n for n in examples | benchmarks if n not in layout}, "layout: examples, benchmarks"


def _blocks_by_name():
    """A block of each kind on the paper's arm (built, not simulated)."""
    from conftest import make_arm_plant

    import drake_fdi
    from drake_fdi.arm import PAPER_FRICTION

    plant = make_arm_plant()
    observer = drake_fdi.MomentumObserver(plant, PAPER_FRICTION)
    return {
        "JointFriction": drake_fdi.JointFriction(plant, PAPER_FRICTION),
        "FaultInjector": drake_fdi.FaultInjector(plant, []),
        "EnergyResidual": drake_fdi.EnergyResidual(plant, PAPER_FRICTION, window=1.0),
        "EnergyThreshold": drake_fdi.EnergyThreshold(plant, window=1.0),
        "FaultDetector": drake_fdi.FaultDetector(),
        "FaultIsolator": drake_fdi.FaultIsolator(plant, drake_fdi.FaultPatterns(plant)),
        "SampledMonitor": drake_fdi.SampledMonitor(plant, PAPER_FRICTION),
        "MomentumObserver": observer,
        "ObserverDiagnoser": drake_fdi.ObserverDiagnoser(observer),
    }


def table_ports(page: Path) -> dict[str, tuple[list[str], list[str]]]:
    """{block: (inputs, outputs)} of a page's block table: the rows whose first cell is
    a block and whose second has ``in → out`` in backticks."""
    out = {}
    for line in page.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) < 2 or "→" not in cells[1]:
            continue
        block = re.match(r"`(\w+)", cells[0])
        if not block:
            continue
        ins, _, outs = cells[1].partition("→")
        out[block.group(1)] = (re.findall(r"`(\w+)`", ins), re.findall(r"`(\w+)`", outs))
    return out


@pytest.mark.parametrize("page", ["README.md", "docs/blocks.md"])
def test_the_block_tables_name_the_blocks_ports(page):
    """Each input and output port the table lists is the block's (in order); the README's
    short table may summarize the sampled monitor's outputs."""
    blocks = _blocks_by_name()
    table = table_ports(ROOT / page)
    assert set(blocks) <= set(table), f"{page}: no row for {sorted(set(blocks) - set(table))}"
    for name, (ins, outs) in table.items():
        if name not in blocks:
            continue
        system = blocks[name]
        inputs = [system.get_input_port(i).get_name() for i in range(system.num_input_ports())]
        outputs = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
        assert ins == inputs, f"{page}: {name} inputs {ins}, the block has {inputs}"
        assert outs and set(outs) <= set(outputs), f"{page}: {name} outputs {outs} not {outputs}"
        if name != "SampledMonitor" or page != "README.md":
            assert outs == outputs[: len(outs)] and len(outs) == len(outputs), (
                f"{page}: {name} outputs {outs}, the block has {outputs}"
            )
