"""The package's shape, read from its source with ``ast`` (nothing is imported): short functions,
short public parameter lists, imports only downward through the floors and never in a circle,
and an import inside a function only with a comment saying why."""

import ast
import io
import tokenize
from functools import cache
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "ohpl"
MAX_LINES = 60  # a function from its ``def`` to the end of its body
MAX_PARAMETERS = 7  # a public function's, ``self`` and ``cls`` not counted

# The floors, lowest first: a module imports only from its own floor or those below.
FLOORS = (
    ("ohpl", "ohpl.threads"),
    ("ohpl.provenance", "ohpl.progress"),
    ("ohpl.proxy",),
    ("ohpl.robot",),
    ("ohpl.analysis",),
    ("ohpl.study",),
    ("ohpl.cli", "ohpl.bench", "ohpl.__main__"),
)


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def modules() -> dict[str, tuple[Path, ast.Module]]:
    """Every module of the package by name: its path and its syntax tree."""
    found = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        found[module_name(path)] = (path, ast.parse(path.read_text(), str(path)))
    return found


def is_package(name: str) -> bool:
    return modules()[name][0].name == "__init__.py"


def floor(name: str) -> int:
    """The floor of module ``name``: that of the longest prefix the floors list."""
    matches = [(len(prefix), i) for i, prefixes in enumerate(FLOORS) for prefix in prefixes
               if name == prefix or name.startswith(prefix + ".")]
    return max(matches)[1]


def where(path: Path, line: int) -> str:
    return f"{path.relative_to(PACKAGE.parent)}:{line}"


def functions(tree: ast.AST):
    """Every function and method in ``tree`` (nested ones too), with its enclosing function
    or None: ``(node, enclosing)``."""
    def visit(node, enclosing):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield child, enclosing
                yield from visit(child, child)
            else:
                yield from visit(child, enclosing)
    yield from visit(tree, None)


def imported_modules(node: ast.Import | ast.ImportFrom, importer: str) -> list[str]:
    """The package's modules an import statement reads: for ``from X import a`` the module
    ``X.a`` where it is one, else ``X`` itself."""
    known = modules()
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names if alias.name in known]
    base = node.module or ""
    if node.level:
        package = importer if is_package(importer) else importer.rpartition(".")[0]
        for _ in range(node.level - 1):
            package = package.rpartition(".")[0]
        base = f"{package}.{base}" if base else package
    if base not in known:
        return []
    submodules = [f"{base}.{alias.name}" for alias in node.names if f"{base}.{alias.name}" in known]
    reads_base = len(submodules) < len(node.names)
    return submodules + ([base] if reads_base else [])


def imports():
    """Every import of one of the package's modules: ``(importer, imported, path, line)``."""
    for name, (path, tree) in modules().items():
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in imported_modules(node, name):
                    if target != name:
                        yield name, target, path, node.lineno


def comment_lines(path: Path) -> set[int]:
    tokens = tokenize.generate_tokens(io.StringIO(path.read_text()).readline)
    return {token.start[0] for token in tokens if token.type == tokenize.COMMENT}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def report(violations: list[str], rule: str) -> str:
    return f"{len(violations)} {rule}:\n  " + "\n  ".join(violations)


def test_functions_are_short():
    long = [f"{where(path, node.lineno)} {node.name}: {node.end_lineno - node.lineno + 1} lines"
            for path, tree in modules().values() for node, _ in functions(tree)
            if node.end_lineno - node.lineno + 1 > MAX_LINES]
    assert not long, report(long, f"functions over {MAX_LINES} lines")


def parameters(node: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    args = node.args
    names = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs]
    names += [a.arg for a in (args.vararg, args.kwarg) if a is not None]
    return [n for n in names if n not in ("self", "cls")]


def test_public_functions_take_few_parameters():
    wide = [f"{where(path, node.lineno)} {node.name}: {len(parameters(node))} parameters"
            for path, tree in modules().values() for node, _ in functions(tree)
            if not node.name.startswith("_") and len(parameters(node)) > MAX_PARAMETERS]
    assert not wide, report(wide, f"public functions with over {MAX_PARAMETERS} parameters")


def test_imports_go_down_the_floors():
    upward = [f"{where(path, line)} {importer} (floor {floor(importer)}) imports {target} (floor {floor(target)})"
              for importer, target, path, line in imports() if floor(target) > floor(importer)]
    assert not upward, report(upward, "imports from a lower floor to a higher one")


def test_no_import_circle():
    """A package's own ``__init__`` is left out: importing any of its modules runs it."""
    graph: dict[str, set[str]] = {}
    for importer, target, _, _ in imports():
        if not importer.startswith(target + "."):
            graph.setdefault(importer, set()).add(target)
    found = [" -> ".join(c) for c in circles(graph)]
    assert not found, report(found, "import circles (modules importing each other, directly or not)")


def function_imports(tree: ast.AST):
    """Every import statement inside a function: ``(node, innermost enclosing function)``."""
    for function, _ in functions(tree):
        stack = list(ast.iter_child_nodes(function))
        while stack:
            node = stack.pop()
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                yield node, function
            elif not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                stack.extend(ast.iter_child_nodes(node))


def test_imports_inside_functions_say_why():
    bare = []
    for path, tree in modules().values():
        commented = comment_lines(path)
        for node, function in function_imports(tree):
            if not commented & set(range(node.lineno - 1, node.end_lineno + 1)):
                names = node.module if isinstance(node, ast.ImportFrom) else node.names[0].name
                bare.append(f"{where(path, node.lineno)} in {function.name}: import of {names}")
    assert not bare, report(sorted(bare), "imports inside a function without a comment (on that line or the one "
                                          "above) saying why they are deferred")


def test_the_rules_see_what_they_check():
    tree = ast.parse("class A:\n    def f(self, a, /, b=1, *args, c, **kw):\n        import os\n        def g():\n"
                     "            from x import y  # deferred: x is slow\n")
    (f, _), (g, enclosing) = functions(tree)
    assert parameters(f) == ["a", "b", "c", "args", "kw"] and enclosing is f
    assert sorted((node.lineno, fn.name) for node, fn in function_imports(tree)) == [(3, "f"), (5, "g")]
    assert circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert floor("ohpl.provenance.manifest") == 1 and floor("ohpl.proxy.agent") == 2 and floor("ohpl.cli") == 6
