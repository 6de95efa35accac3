"""The package's layering: each package imports only the packages below it, and the core stays pure.

Imports are read from the source (every ``import``, at module level or inside a function), so a
lazy import cannot slip past. The direction of the data path, bottom up:

    core <- wire <- config <- pipeline <- service <- demo, bench <- cli
    core <- wire <- bag <- recording (offline replay also runs the pipeline)
    core <- render;  core, wire, bag <- sim;  core, wire <- client (what users' code reads the map with)
    core, wire, config, render, client, service <- view (the live page, a client of the service) <- cli
    core <- compiled (numba twins of the core's loops, same bits) <- pipeline, service, bench
    core <- segment (ground segmentation of raw clouds) <- config, pipeline, bench

Nothing imports ``cli`` but the entry points (``python -m slopemap``); Zenoh stays in the shell.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import slopemap

PACKAGE_DIR = Path(slopemap.__file__).parent

#: package -> the other packages of slopemap it may import (the root module, ``slopemap``, is open to all).
MAY_IMPORT: dict[str, frozenset[str]] = {
    "core": frozenset(),
    "compiled": frozenset({"core"}),
    "wire": frozenset({"core"}),
    "config": frozenset({"core", "segment"}),
    "render": frozenset({"core"}),
    "client": frozenset({"core", "wire"}),
    "plan": frozenset({"core"}),
    "segment": frozenset({"core"}),
    "bag": frozenset({"core", "wire"}),
    "sim": frozenset({"core", "wire", "bag"}),
    "pipeline": frozenset({"core", "wire", "config", "compiled", "segment"}),
    "service": frozenset({"core", "wire", "config", "pipeline", "compiled"}),
    "recording": frozenset({"core", "wire", "config", "pipeline", "bag", "render", "client"}),
    "demo": frozenset({"core", "wire", "config", "pipeline", "service", "sim", "render", "client", "plan"}),
    "bench": frozenset({"core", "wire", "config", "pipeline", "service", "sim", "compiled", "segment"}),
    "view": frozenset({"core", "wire", "config", "render", "client", "service"}),
    "cli": frozenset({"core", "wire", "config", "pipeline", "service", "bag", "sim", "render", "recording", "demo",
                      "bench", "client", "plan", "view", "compiled", "segment"}),
}
#: Packages that must work without a Zenoh session: the method, its codecs and everything offline.
NO_ZENOH = ("core", "wire", "config", "render", "bag", "sim", "pipeline", "plan", "compiled", "segment")
#: The entry points, which alone may import the CLI.
ENTRY_POINTS = ("slopemap.__main__",)


def _modules() -> list[tuple[str, Path]]:
    """``(dotted name, path)`` of every module of the package."""
    out = []
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        parts = path.relative_to(PACKAGE_DIR).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append((".".join(("slopemap", *parts)), path))
    return out


def _imports(name: str, path: Path) -> list[tuple[int, str]]:
    """``(line, imported module)`` of every import in a module, relative imports resolved."""
    is_package = path.name == "__init__.py"
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")[: len(name.split(".")) - node.level + (1 if is_package else 0)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            # ``from slopemap import wire`` imports the package slopemap.wire; ``__version__`` is the root's
            if module == "slopemap":
                found += [(node.lineno, f"slopemap.{alias.name}" if _is_module(alias.name) else "slopemap")
                          for alias in node.names]
            else:
                found.append((node.lineno, module))
    return found


def _is_module(name: str) -> bool:
    return (PACKAGE_DIR / name).is_dir() or (PACKAGE_DIR / f"{name}.py").is_file()


def _package(dotted: str) -> str:
    """The package of ``slopemap.<package>...``; '' for the root and its loose modules (``__main__``)."""
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 and (PACKAGE_DIR / parts[1]).is_dir() else ""


def _where(path: Path, line: int) -> str:
    return f"{path.relative_to(PACKAGE_DIR.parent)}:{line}"


def _violations(rule) -> list[str]:
    bad = []
    for name, path in _modules():
        for line, imported in _imports(name, path):
            why = rule(name, imported)
            if why:
                bad.append(f"{_where(path, line)} imports {imported}: {why}")
    return bad


def _layer_rule(importer: str, imported: str) -> str | None:
    if not imported.startswith("slopemap."):
        return None
    own, other = _package(importer), _package(imported)
    if own == other or own == "" or other == "":
        return None
    allowed = MAY_IMPORT.get(own, frozenset())
    if other in allowed:
        return None
    return f"{own} may import only {', '.join(sorted(allowed)) or 'nothing else of slopemap'}"


def test_every_package_has_a_place_in_the_layering():
    packages = {p.name for p in PACKAGE_DIR.iterdir() if (p / "__init__.py").is_file()}
    assert packages == set(MAY_IMPORT), (
        f"packages without a rule: {sorted(packages - set(MAY_IMPORT))}; rules without a package: "
        f"{sorted(set(MAY_IMPORT) - packages)}")


def test_each_package_imports_only_the_packages_below_it():
    bad = _violations(_layer_rule)
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_nothing_imports_the_cli_but_the_entry_points():
    def rule(importer: str, imported: str) -> str | None:
        if _package(imported) != "cli" or _package(importer) == "cli":
            return None
        if importer in ENTRY_POINTS:
            return None
        return "library code never imports the command line"

    bad = _violations(rule)
    assert not bad, "\n".join(bad)


def test_zenoh_stays_in_the_shell():
    def rule(importer: str, imported: str) -> str | None:
        if imported.split(".")[0] == "zenoh" and _package(importer) in NO_ZENOH:
            return f"{_package(importer)} must run without a Zenoh session"
        return None

    bad = _violations(rule)
    assert not bad, "\n".join(bad)


def test_the_core_imports_only_numpy_opencv_and_the_standard_library():
    def rule(importer: str, imported: str) -> str | None:
        if _package(importer) != "core":
            return None
        top = imported.split(".")[0]
        if top in ("numpy", "cv2", "slopemap") or top in sys.stdlib_module_names:
            return None
        return "the core is numpy and OpenCV only"

    bad = _violations(rule)
    assert not bad, "\n".join(bad)


def test_importing_the_core_pulls_in_no_transport_codec_or_config_library():
    code = ("import sys, slopemap.core, slopemap.core.tiles; "
            "bad = [m for m in ('zenoh', 'msgpack', 'pydantic', 'rosbags', 'psutil')"
            " if m in sys.modules]; print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"slopemap.core imported {out}"


def test_the_rules_see_a_lazy_import_inside_a_function(tmp_path):
    module = tmp_path / "probe.py"
    module.write_text("def f():\n    from slopemap.service import session\n    import zenoh\n")
    assert _imports("slopemap.pipeline.probe", module) == [(2, "slopemap.service"), (3, "zenoh")]
    assert "pipeline may import only compiled, config, core, segment, wire" in _layer_rule("slopemap.pipeline.probe",
                                                                                         "slopemap.service")
