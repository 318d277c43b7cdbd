"""The tree's own rules: imports run one way, modules stay small, the docs stand on their own."""

import ast
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SRC = ROOT / "src"
MAX_MODULE_LINES = 400


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted((SRC / "rlsar").rglob("*.py")):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(path: Path, name: str, modules: dict[str, Path]) -> set[str]:
    """rlsar modules that ``path`` imports anywhere (inside functions too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    tree = ast.parse(path.read_text())
    typing_only = {id(n) for block in ast.walk(tree) if isinstance(block, ast.If)
                   and ast.unparse(block.test).endswith("TYPE_CHECKING")
                   for stmt in block.body for n in ast.walk(stmt)}  # never run: not a cycle
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in modules else base)
    return {m for m in found if m in modules and m != name}


def test_no_import_cycle_in_src():
    modules = _modules()
    graph = {name: _imports(path, name, modules) for name, path in modules.items()}
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(name: str, path: list[str]) -> None:
        state[name] = 1
        for dep in sorted(graph[name]):
            if state.get(dep) == 1:
                cycle = path[path.index(dep):] + [dep] if dep in path else [name, dep]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, path + [dep])
        state[name] = 2

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])


def _layers() -> dict[str, int]:
    """The layer of each package and top-level module, as docs/architecture.md draws them."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    block = text.split("## Which way the imports run", 1)[1].split("```", 2)[1]
    layers = {}
    for line in block.strip().splitlines():
        rank, names = line.split(None, 1)
        layers.update({n.strip(): int(rank) for n in names.split(",")})
    return layers


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "rlsar"


def test_imports_run_down_the_layers_the_docs_draw():
    modules = _modules()
    layers = _layers()
    missing = sorted({_package(m) for m in modules} - set(layers) - {"rlsar"})
    assert not missing, f"docs/architecture.md places no layer for {missing}"
    wrong = []
    for name, path in modules.items():
        here = _package(name)
        if here == "rlsar":  # the package's own __init__ (lazy names only)
            continue
        for dep in _imports(path, name, modules):
            there = _package(dep)
            if there not in (here, "rlsar") and layers[there] >= layers[here]:
                wrong.append(f"{name} -> {dep} ({here} {layers[here]} -> {there} {layers[there]})")
    assert not wrong, "imports that run sideways or up: " + "; ".join(wrong)


def test_the_cycle_check_catches_a_cycle(tmp_path):
    pkg = tmp_path / "rlsar"
    pkg.mkdir()
    (pkg / "a.py").write_text("def f():\n    from rlsar.b import g\n")
    (pkg / "b.py").write_text("from rlsar import a\n")
    modules = {"rlsar.a": pkg / "a.py", "rlsar.b": pkg / "b.py", "rlsar": pkg / "__init__.py"}
    assert _imports(pkg / "a.py", "rlsar.a", modules) == {"rlsar.b"}
    assert _imports(pkg / "b.py", "rlsar.b", modules) == {"rlsar.a"}


def test_no_module_is_over_400_lines():
    long = {str(p.relative_to(SRC)): n for p in (SRC / "rlsar").rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"


def test_no_tracked_file_points_outside_the_project():
    """Users never see the developers' shared folder: the project documents itself."""
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    bad = []
    for name in files:
        if name.startswith("tests/") or not (ROOT / name).is_file():
            continue
        try:
            text = (ROOT / name).read_text()
        except UnicodeDecodeError:
            continue
        for needle in ("../shared", "SPEC.md", "DESIGN.md"):
            if needle in text:
                bad.append(f"{name}: {needle}")
    assert not bad, "tracked files name the developers' shared folder: " + "; ".join(bad)


def test_config_reference_lists_every_key():
    import dataclasses

    from rlsar.config import Settings

    text = (ROOT / "docs" / "config.md").read_text()
    settings = Settings()
    missing = []
    for section in dataclasses.fields(settings):
        body = text.split(f"## [{section.name}]", 1)
        if len(body) < 2:
            missing.append(f"[{section.name}]")
            continue
        body = body[1].split("\n## ", 1)[0]
        missing += [f"{section.name}.{f.name}"
                    for f in dataclasses.fields(getattr(settings, section.name))
                    if f"| `{f.name}` |" not in body]
    assert not missing, f"docs/config.md lacks {missing}"


HEAVY = ("numba", "pyarrow", "matplotlib", "torch", "rerun", "gymnasium", "stable_baselines3",
         "scipy", "zmq", "serial")


def test_the_command_line_core_loads_no_heavy_library():
    """``rlsar --help`` and the edge agent's start pay for none of the server's libraries."""
    import sys

    code = ("import sys, rlsar.cli, rlsar.cli.hardware; "
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_localize_without_the_inventory_loads_only_what_it_needs(tmp_path):
    """``rlsar localize --no-db`` on CSV files opens no database and loads no Arrow compute."""
    import sys

    from rlsar.records import write_feedback, write_reads
    from tests.synthetic import path_log

    log = path_log({"E1": (1.0, 1.0, 0.5)})
    write_reads(log.reads, tmp_path / "m.csv")
    write_feedback(log.feedback, tmp_path / "f.csv")
    unneeded = ("rlsar.inventory.store", "rlsar.inventory.engines", "sqlite3", "psycopg",
                "pyarrow.compute", "pyarrow.parquet", "rlsar.planning", "matplotlib", "torch")
    code = ("import sys; from rlsar.cli import main; "
            f"main(['localize', '-m', {str(tmp_path / 'm.csv')!r}, '-f', {str(tmp_path / 'f.csv')!r}, "
            f"'--no-db', '--json', {str(tmp_path / 'out.json')!r}]); "
            f"print(sorted(m for m in {unneeded!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
    assert (tmp_path / "out.json").is_file()


def test_every_extra_library_names_an_extra_that_pyproject_declares():
    import tomllib

    from rlsar.errors import EXTRAS

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert not {extra for extra in EXTRAS.values()} - set(declared)
    for needs in (("numba", "server"), ("zmq", "edge"), ("gymnasium", "rl")):
        module, extra = needs
        assert EXTRAS[module] == extra
        assert any(module.replace("zmq", "pyzmq").replace("serial", "pyserial") in d
                   for d in declared[extra]), (module, declared[extra])


def test_a_missing_extra_is_one_line_with_its_pip_line(tmp_path):
    import sys

    code = ("import sys; sys.modules['rerun'] = None; from rlsar.cli import main; "
            f"sys.exit(main(['simulate', '--scene', 'store', '--max-steps', '0', '--no-db', '--quiet', "
            f"'--twin', {str(tmp_path / 't.rrd')!r}, '--json', {str(tmp_path / 'o.json')!r}]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1, out.stderr
    assert lines[0].startswith("rlsar: error: the digital twin (--twin, --twin-live) needs the "
                               "server extra: pip install 'rlsar[server]'"), lines[0]


def test_a_plain_import_of_an_extras_library_is_the_same_one_line():
    from rlsar.errors import DependencyNotInstalled, RlsarError, missing_dependency

    error = missing_dependency(ModuleNotFoundError("No module named 'numba'", name="numba"))
    assert isinstance(error, DependencyNotInstalled) and isinstance(error, RlsarError)
    assert "needs the server extra: pip install 'rlsar[server]'" in str(error)
    assert missing_dependency(ModuleNotFoundError("No module named 'x'", name="x")) is None


def test_tests_mirror_the_package():
    """tests/X/ tests src/rlsar/X/; a test at the top tests a top-level module (or the tree)."""
    packages = {p.name for p in (SRC / "rlsar").iterdir() if (p / "__init__.py").exists()}
    modules = {p.stem for p in (SRC / "rlsar").glob("*.py")}
    tests = ROOT / "tests"
    folders = {p.name for p in tests.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert folders <= packages, f"test folders with no package: {sorted(folders - packages)}"
    loose = {p.stem.removeprefix("test_") for p in tests.glob("test_*.py")}
    assert loose <= modules | {"house"}, f"top-level tests of no module: {sorted(loose - modules)}"


def test_every_declared_marker_is_used():
    import re
    import tomllib

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    names = {m.split(":")[0].strip() for m in declared["markers"]}
    used = set()
    for path in (ROOT / "tests").rglob("*.py"):
        used |= set(re.findall(r"pytest\.mark\.(\w+)", path.read_text()))
    assert names <= used, f"markers declared and never used: {sorted(names - used)}"


def test_docs_stay_small_and_the_readme_short():
    files = subprocess.run(["git", "ls-files", "docs"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    size = sum((ROOT / f).stat().st_size for f in files if (ROOT / f).is_file())
    assert size < 5_000_000, f"tracked docs/ hold {size / 1e6:.1f} MB"
    assert len((ROOT / "README.md").read_text().splitlines()) < 200
    assert len((ROOT / "docs" / "results.md").read_text().splitlines()) <= 300


def test_the_generated_results_tables_are_up_to_date():
    import sys

    done = subprocess.run([sys.executable, str(ROOT / "tools" / "results_summary.py"), "--check"],
                          cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def test_the_readme_layout_names_every_module():
    text = (ROOT / "README.md").read_text()
    block = text.split("## Layout", 1)[1].split("```", 2)[1]
    missing = []
    for path in sorted((SRC / "rlsar").rglob("*.py")):
        if path.name in ("__init__.py", "__main__.py"):
            continue
        if path.stem not in block:
            missing.append(str(path.relative_to(SRC)))
    assert not missing, f"the README's layout misses {missing}"


def test_the_architecture_rooms_name_every_module():
    text = (ROOT / "docs" / "architecture.md").read_text()
    rooms = text.split("## The rooms", 1)[1].split("\n## ", 1)[0]
    missing = [str(p.relative_to(SRC)) for p in sorted((SRC / "rlsar").rglob("*.py"))
               if p.name not in ("__init__.py", "__main__.py")
               and f"`{p.stem}`" not in rooms and f"`{p.stem}.py`" not in rooms]
    assert not missing, f"docs/architecture.md's rooms miss {missing}"


def test_the_planner_names_the_help_lists_are_the_registry_s():
    from rlsar.planner import PLANNER_HELP, PLANNER_NAMES
    from rlsar.planning.registry import planner_names

    assert sorted(PLANNER_NAMES) == planner_names()
    assert all(name in PLANNER_HELP for name in PLANNER_NAMES)


def _slug(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces as hyphens."""
    import re

    text = re.sub(r"[`*_]|<[^>]+>", "", heading.strip().lower())
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    """Every heading's anchor in a Markdown file (repeats numbered as GitHub does)."""
    seen: dict[str, int] = {}
    out = set()
    fenced = False
    for line in path.read_text().splitlines():
        if line.startswith("```"):
            fenced = not fenced
        if fenced or not line.startswith("#"):
            continue
        slug = _slug(line.lstrip("#"))
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def test_every_link_and_anchor_in_the_readme_and_docs_resolves():
    import re

    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    broken = []
    for md in files:
        text = re.sub(r"```.*?```", "", md.read_text(), flags=re.S)
        targets = re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", text)
        targets += re.findall(r"<img[^>]+src=\"([^\"]+)\"", text)
        for target in targets:
            if re.match(r"[a-z]+:", target):  # http, https, mailto: outside the tree
                continue
            file_part, _, anchor = target.partition("#")
            dest = (md.parent / file_part).resolve() if file_part else md
            where = f"{md.relative_to(ROOT)}: {target}"
            if not dest.exists():
                broken.append(f"{where} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                broken.append(f"{where} (no heading #{anchor})")
    assert not broken, "\n".join(broken)
