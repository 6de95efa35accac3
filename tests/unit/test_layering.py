"""The house's layering: the service and its lab, each package importing only the packages below it.

Two distributions live in the repository. The service (``slopemap``, ``service/``) is what a vehicle
installs; the lab (``slopemap_lab``, ``lab/``: the simulator, demo, benchmarks and planner) imports
the service and is never imported by it. Imports are read from the source (every ``import``, at
module level or inside a function), so a lazy import cannot slip past. The service's data path,
bottom up:

    core <- wire <- config <- pipeline <- service <- view <- cli
    core, wire, config <- ros2 (rmw_zenoh's keys, tokens, attachments, type hashes; no session) <- service
    core <- compiled (numba twins of the core's loops, same bits) <- segment, pipeline, service
    core, compiled <- segment (ground segmentation of raw clouds) <- config, pipeline
    core, wire <- bag <- recording (offline replay runs the pipeline, renders, reads Status)
    core <- render;  core, wire <- client (what users' code reads the map with)

The lab, over the service:

    slopemap <- plan;  slopemap <- sim;  slopemap, sim, plan, process <- demo;  slopemap, sim, process <- bench
    slopemap, sim, demo, bench <- slopemap_lab.cli (the ``slopemap.commands`` entry points)

Nothing imports a ``cli`` but the entry points; Zenoh stays in the shell. What ``import
slopemap.config`` and a ``serve`` without raw sources load is held too: no scipy, Patchwork++,
aiohttp or Foxglove until a feature that needs it is configured.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import slopemap
import slopemap_lab

SERVICE_DIR = Path(slopemap.__file__).parent
LAB_DIR = Path(slopemap_lab.__file__).parent
#: distribution's top-level package -> its directory
ROOTS = {"slopemap": SERVICE_DIR, "slopemap_lab": LAB_DIR}

#: service package -> the other packages of slopemap it may import (the root module is open to all).
SERVICE_MAY_IMPORT: dict[str, frozenset[str]] = {
    "core": frozenset(),
    "compiled": frozenset({"core"}),
    "wire": frozenset({"core"}),
    "segment": frozenset({"core", "compiled"}),
    "config": frozenset({"core", "segment"}),
    "render": frozenset({"core"}),
    "client": frozenset({"core", "wire"}),
    "bag": frozenset({"core", "wire"}),
    "pipeline": frozenset({"core", "wire", "config", "compiled", "segment"}),
    "ros2": frozenset({"core", "wire", "config"}),
    "service": frozenset({"core", "wire", "config", "pipeline", "compiled", "ros2"}),
    "recording": frozenset({"core", "wire", "config", "pipeline", "bag", "render", "client"}),
    "view": frozenset({"core", "wire", "config", "render", "client", "service"}),
    "cli": frozenset({"core", "wire", "config", "pipeline", "service", "bag", "render", "recording",
                      "client", "view", "compiled", "segment", "ros2"}),
}
#: lab package (or loose module) -> the other parts of the lab it may import; the whole service is below it.
LAB_MAY_IMPORT: dict[str, frozenset[str]] = {
    "plan": frozenset(),
    "sim": frozenset(),
    "process": frozenset(),
    "demo": frozenset({"sim", "plan", "process"}),
    "bench": frozenset({"sim", "process"}),
    "cli": frozenset({"sim", "demo", "bench"}),
}
#: Service packages that must work without a Zenoh session: the method, its codecs and everything offline.
NO_ZENOH = ("core", "wire", "config", "render", "bag", "pipeline", "compiled", "segment", "ros2")
#: The entry points, which alone may import the service's CLI: ``python -m slopemap`` and the lab's commands.
ENTRY_POINTS = ("slopemap.__main__",)
#: Libraries a service that maps ground clouds never needs: each loads only with the feature that uses it.
#: (numba's own start checks the version of an installed scipy, so the top package may load with the
#: compiled kernels where the lab or the tests installed it; its sparse graph code must not: the
#: service no longer uses it.)
HEAVY = ("scipy.sparse", "pypatchworkpp", "aiohttp", "foxglove", "skimage")


def _modules() -> list[tuple[str, Path]]:
    """``(dotted name, path)`` of every module of both distributions."""
    out = []
    for root, directory in ROOTS.items():
        for path in sorted(directory.rglob("*.py")):
            parts = path.relative_to(directory).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out.append((".".join((root, *parts)), path))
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
            if module in ROOTS:
                found += [(node.lineno, f"{module}.{alias.name}" if _is_part(module, alias.name) else module)
                          for alias in node.names]
            else:
                found.append((node.lineno, module))
    return found


def _is_part(root: str, name: str) -> bool:
    return (ROOTS[root] / name).is_dir() or (ROOTS[root] / f"{name}.py").is_file()


def _part(dotted: str) -> tuple[str, str]:
    """``(distribution root, package or loose module)`` of a dotted name; ``("", "")`` outside both,
    and ``(root, "")`` for a root package itself and its ``__main__``."""
    parts = dotted.split(".")
    if parts[0] not in ROOTS:
        return "", ""
    if len(parts) > 1 and parts[1] != "__main__" and _is_part(parts[0], parts[1]):
        return parts[0], parts[1]
    return parts[0], ""


def _where(path: Path, line: int) -> str:
    for directory in ROOTS.values():
        if path.is_relative_to(directory):
            return f"{path.relative_to(directory.parent)}:{line}"
    return f"{path}:{line}"


def _violations(rule) -> list[str]:
    bad = []
    for name, path in _modules():
        for line, imported in _imports(name, path):
            why = rule(name, imported)
            if why:
                bad.append(f"{_where(path, line)} imports {imported}: {why}")
    return bad


def _layer_rule(importer: str, imported: str) -> str | None:
    (own_root, own), (other_root, other) = _part(importer), _part(imported)
    if not other_root or (own_root, own) == (other_root, other) or not own or not other:
        return None
    if own_root == "slopemap":
        if other_root == "slopemap_lab":
            return "the service never imports its lab"
        allowed = SERVICE_MAY_IMPORT.get(own, frozenset())
        return None if other in allowed else (
            f"{own} may import only {', '.join(sorted(allowed)) or 'nothing else of slopemap'}")
    if other_root == "slopemap":
        return "the service's command line is the service's own" if other == "cli" and own != "cli" else None
    allowed = LAB_MAY_IMPORT.get(own, frozenset())
    return None if other in allowed else (
        f"the lab's {own} may import only {', '.join(sorted(allowed)) or 'the service'}")


def test_every_package_has_a_place_in_the_layering():
    for root, rules in (("slopemap", SERVICE_MAY_IMPORT), ("slopemap_lab", LAB_MAY_IMPORT)):
        directory = ROOTS[root]
        parts = {p.name for p in directory.iterdir() if (p / "__init__.py").is_file()}
        if root == "slopemap_lab":
            parts |= {p.stem for p in directory.glob("*.py") if p.stem != "__init__"}
        assert parts == set(rules), (
            f"{root}: parts without a rule: {sorted(parts - set(rules))}; rules without a part: "
            f"{sorted(set(rules) - parts)}")


def test_each_package_imports_only_the_packages_below_it():
    bad = _violations(_layer_rule)
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_nothing_imports_a_command_line_but_the_entry_points_and_the_lab_commands():
    def rule(importer: str, imported: str) -> str | None:
        (own_root, own), (_, other) = _part(importer), _part(imported)
        if other != "cli" or own == "cli" or importer in ENTRY_POINTS:
            return None
        return "library code never imports the command line"

    bad = _violations(rule)
    assert not bad, "\n".join(bad)


def test_zenoh_stays_in_the_shell():
    def rule(importer: str, imported: str) -> str | None:
        root, own = _part(importer)
        if imported.split(".")[0] == "zenoh" and root == "slopemap" and own in NO_ZENOH:
            return f"{own} must run without a Zenoh session"
        return None

    bad = _violations(rule)
    assert not bad, "\n".join(bad)


def test_the_core_imports_only_numpy_opencv_and_the_standard_library():
    def rule(importer: str, imported: str) -> str | None:
        if _part(importer) != ("slopemap", "core"):
            return None
        top = imported.split(".")[0]
        if top in ("numpy", "cv2", "slopemap") or top in sys.stdlib_module_names:
            return None
        return "the core is numpy and OpenCV only"

    bad = _violations(rule)
    assert not bad, "\n".join(bad)


def _loaded(code: str, names: tuple[str, ...]) -> list[str]:
    """Which of ``names`` a fresh interpreter has loaded after running ``code``."""
    probe = f"{code}\nimport sys\nprint(','.join(m for m in {names!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return [m for m in out.stdout.strip().splitlines()[-1].split(",") if m] if out.stdout.strip() else []


def test_importing_the_core_pulls_in_no_transport_codec_or_config_library():
    loaded = _loaded("import slopemap.core, slopemap.core.tiles",
                     ("zenoh", "msgpack", "pydantic", "rosbags", "psutil", "slopemap_lab", *HEAVY))
    assert loaded == [], f"slopemap.core imported {loaded}"


def test_reading_the_configuration_loads_no_heavy_library():
    loaded = _loaded("import slopemap.config; slopemap.config.load()", (*HEAVY, "slopemap_lab", "numba"))
    assert loaded == [], f"slopemap.config imported {loaded}"


def test_building_the_command_line_loads_no_heavy_library():
    # The lab's command modules load here where the lab is installed; they import their work lazily.
    loaded = _loaded("import slopemap.cli; slopemap.cli.build_parser()", (*HEAVY, "numba"))
    assert loaded == [], f"the command line's parser imported {loaded}"


def test_serve_without_raw_sources_loads_no_heavy_library():
    # The service runs in the probe's interpreter until its token is seen, then stops on SIGTERM, as
    # it would in a container; what it had loaded by then is printed.
    code = """
import os, signal, threading, time
from slopemap import cli
from slopemap.service.session import endpoints_config, free_loopback_port, loopback_endpoint
import zenoh

endpoint = loopback_endpoint(free_loopback_port())

def stop_when_alive():
    time.sleep(0.2)
    with zenoh.open(endpoints_config(mode="peer", connect=[endpoint], listen=[])) as s:
        for _ in range(300):
            if any(r.ok is not None for r in s.liveliness().get("budget/slope_map/alive", timeout=1.0)):
                break
            time.sleep(0.05)
    os.kill(os.getpid(), signal.SIGTERM)

threading.Thread(target=stop_when_alive, daemon=True).start()
assert cli.main(["serve", "--mode", "peer", "--listen", endpoint, "--ns", "budget",
                 "--set", 'zenoh.overrides={"scouting/multicast/enabled"=false}']) == 0
"""
    loaded = _loaded(code, HEAVY)
    assert loaded == [], f"serve with ground-cloud sources only imported {loaded}"


def test_the_rules_see_a_lazy_import_inside_a_function(tmp_path):
    module = tmp_path / "probe.py"
    module.write_text("def f():\n    from slopemap.service import session\n    import zenoh\n")
    assert _imports("slopemap.pipeline.probe", module) == [(2, "slopemap.service"), (3, "zenoh")]
    assert "pipeline may import only compiled, config, core, segment, wire" in _layer_rule("slopemap.pipeline.probe",
                                                                                         "slopemap.service")


def test_the_service_importing_its_lab_is_refused():
    assert _layer_rule("slopemap.service.publisher", "slopemap_lab.sim.scenes") == "the service never imports its lab"
    assert _layer_rule("slopemap_lab.demo.run", "slopemap.service.session") is None
