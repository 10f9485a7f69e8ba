"""The server's packages depend one way: cli → web → viewer → game → robot.

Read from the source (every ``import``, including those inside functions and
under ``TYPE_CHECKING``), so a dependency against the direction fails here
even when it is imported late.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from server.settings import REPO

SERVER = REPO / "server"

#: Package → the server packages it must not import.
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "server.robot": ("server.game", "server.viewer", "server.web", "server.cli", "server.client"),
    "server.game": ("server.viewer", "server.web", "server.cli", "server.client"),
    "server.viewer": ("server.web", "server.cli", "server.client"),
    "server.web": ("server.cli", "server.client"),
    "server.client": ("server.cli", "server.viewer"),
    "server.paths": ("server.",),
    "server.settings": ("server.game", "server.viewer", "server.web", "server.cli"),
}


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every module ``path`` imports, anywhere in the file."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def server_modules() -> dict[str, set[str]]:
    return {module_name(p): imports(p) for p in sorted(SERVER.rglob("*.py"))}


def within(module: str, package: str) -> bool:
    return module == package or module.startswith(
        package if package.endswith(".") else f"{package}."
    )


def test_no_package_imports_against_the_direction():
    wrong = [
        f"{module} imports {target}"
        for module, targets in server_modules().items()
        for package, forbidden in FORBIDDEN.items()
        if within(module, package)
        for target in sorted(targets)
        if any(within(target, f) for f in forbidden)
    ]
    assert wrong == []


def test_the_routers_do_not_import_the_scene():
    """Only ``pages``, viser's relay, imports viser (for its client page); none the scene."""
    wrong = [
        f"{module} imports {target}"
        for module, targets in server_modules().items()
        if within(module, "server.web.routers")
        for target in sorted(targets)
        if within(target, "server.viewer")
        or (within(target, "viser") and module != "server.web.routers.pages")
    ]
    assert wrong == []


def test_the_panel_and_the_meshes_do_not_import_viser():
    """The panel's text and the geometry are testable without viser."""
    modules = server_modules()
    for name in ("server.viewer.panel", "server.viewer.meshes"):
        assert not any(within(t, "viser") for t in modules[name]), name


def test_the_catalogue_does_not_import_the_upload_store():
    (targets,) = [t for m, t in server_modules().items() if m == "server.game.catalogue"]
    assert not any(within(t, "server.game.uploads") for t in targets)


def test_the_module_rules_name_existing_packages():
    names = set(server_modules())
    assert all(package in names for package in FORBIDDEN if not package.endswith("."))


#: What crosses a boundary is a typed model, never a dict, a tuple keyed by a string,
#: or a label parsed back from its text (``clp.recordings.parse_label`` does that).
UNTYPED = {
    "an event as a dict": re.compile(r"\bEvent\s*=\s*dict\b"),
    "a tuple dispatched on its first item": re.compile(r"\w+\[0\]\s*(==|!=|in)\s*\(?\s*[\"']"),
    "a tuple keyed by a message kind": re.compile(
        r"\(\s*[\"'](sample|samples|start|end|threshold)[\"']\s*,"
    ),
    "a label parsed by slicing": re.compile(r"\blabel\w*\[\s*-?\d*\s*(:\s*-?\d*\s*)?\]"),
    "a label split at its parenthesis": re.compile(r"\.split\(\s*[\"'][()][\"']"),
}


def test_no_untyped_events_messages_or_label_parsing_in_server():
    found = [
        f"{path.relative_to(REPO)}:{n}: {what}: {line.strip()}"
        for path in sorted(SERVER.rglob("*.py"))
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        for what, pattern in UNTYPED.items()
        if pattern.search(line)
    ]
    assert found == []


def test_the_untyped_patterns_find_what_they_name():
    examples = {
        "an event as a dict": "Event = dict[str, Any]",
        "a tuple dispatched on its first item": 'if item[0] == "sample":',
        "a tuple keyed by a message kind": 'return [("end", realtime)]',
        "a label parsed by slicing": "action, obj = label[0], label[2:-1]",
        "a label split at its parenthesis": 'action, rest = label.split("(")',
    }
    assert {
        what: bool(UNTYPED[what].search(line)) for what, line in examples.items()
    } == dict.fromkeys(examples, True)
