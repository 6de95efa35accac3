"""The deployment files agree with each other and with the package: pinned versions, mounted
files that exist, zenoh configs that zenoh accepts, keys that match the service's defaults."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import tomllib
from pathlib import Path

import pytest
import zenoh
from ruamel.yaml import YAML

from slopemap.config import KeysSection, load
from slopemap.service.publisher import speed_mask_topic

REPO = Path(__file__).resolve().parents[2]
DEPLOY = REPO / "deploy"
COMPOSE_FILES = ["docker-compose.yml", "docker-compose.secure.yml"]
ZENOH_CONFIGS = sorted(p.relative_to(DEPLOY).as_posix() for p in (DEPLOY / "zenoh").rglob("*.json5"))
PIN = re.compile(r"^([A-Za-z0-9_.\-\[\]]+)==([0-9][A-Za-z0-9.+\-]*)$")


def _pyproject() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())


def _zenoh_version() -> str:
    for dep in _pyproject()["project"]["dependencies"]:
        name, _, version = dep.partition("==")
        if name.strip() == "eclipse-zenoh":
            return version.strip()
    raise AssertionError("eclipse-zenoh is not a dependency")


def _compose(name: str) -> dict:
    yaml = pytest.importorskip("ruamel.yaml")  # installed with rosbags
    return yaml.YAML(typ="safe", pure=True).load((DEPLOY / name).read_text())


def _zconf(rel: str, key: str):
    return json.loads(zenoh.Config.from_file(str(DEPLOY / rel)).get_json(key))


def _dockerfile() -> list[tuple[str, str]]:
    """``(INSTRUCTION, arguments)`` of the Dockerfile, continuation lines joined, comments dropped."""
    text = re.sub(r"\\\n", " ", (REPO / "Dockerfile").read_text())
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


# ------------------------------------------------------------------ pinned, and the same pins


def test_every_dependency_in_pyproject_is_pinned_exactly():
    project = _pyproject()["project"]
    deps = list(project["dependencies"])
    for extra in project.get("optional-dependencies", {}).values():
        deps.extend(extra)
    assert deps
    loose = [d for d in deps if not PIN.match(d.replace(" ", ""))]
    assert not loose, f"not pinned with ==: {loose}"


def test_makefile_and_dockerfile_both_install_the_pyproject_set():
    makefile = (REPO / "Makefile").read_text()
    assert re.search(r"pip install[^\n]*-e '\.\[test\]'", makefile), "the Makefile installs from pyproject"
    steps = _dockerfile()
    runs = " && ".join(args for word, args in steps if word == "RUN")
    installs = [seg.strip() for seg in re.split(r"&&|;", runs) if "pip install" in seg]
    assert installs, "the Dockerfile runs pip install"
    # The dependencies come from pyproject.toml's own list (a layer of their own), the project
    # without dependencies after it: no second, hand-kept list of packages.
    assert re.search(r"tomllib\.load\(open\(\"pyproject\.toml\", \"rb\"\)\)\[\"project\"\]\[\"dependencies\"\]"
                     r"[^&]*> requirements\.txt", runs), "requirements.txt is written from pyproject's dependencies"
    for seg in installs:
        argv = shlex.split(seg)
        targets = [a for a in argv[argv.index("install") + 1:] if not a.startswith("-")]
        assert targets in (["."], ["requirements.txt"]), f"the Dockerfile installs only pyproject's set, got {seg!r}"
        if targets == ["."]:
            assert "--no-deps" in argv, seg
        else:
            assert argv[argv.index("requirements.txt") - 1] == "-r", seg
    copies = " ".join(args for word, args in steps if word == "COPY")
    assert "pyproject.toml" in copies and "service" in copies and "lab" not in copies


def test_dockerfile_base_is_a_pinned_slim_python_3_11_by_default():
    steps = _dockerfile()
    bases = [args for word, args in steps if word == "FROM"]
    assert bases == ["${BASE}"], "one stage, its base a build argument (an offline build passes a local one)"
    default = next(args for word, args in steps if word == "ARG" and args.startswith("BASE="))
    image = default.split("=", 1)[1]
    assert re.fullmatch(r"python:3\.11(\.\d+)?-slim-[a-z]+(@sha256:[0-9a-f]{64})?", image), image


def test_dockerfile_runs_serve_as_non_root_with_a_health_check():
    steps = dict((w, a) for w, a in _dockerfile())  # last of each instruction wins, as in Docker
    user = steps["USER"].split(":")[0]
    assert user not in ("", "0", "root")
    assert json.loads(steps["ENTRYPOINT"])[:2] == ["slopemap", "serve"]
    health = steps["HEALTHCHECK"]
    cmd = json.loads(health[health.index("CMD") + 3:].strip())
    assert cmd[:2] == ["slopemap", "health"]
    assert "--timeout" in cmd
    env = steps["ENV"]
    assert "SLOPEMAP_CONFIG=/etc/slopemap/slopemap.toml" in env


def test_dockerfile_copies_only_files_that_exist_and_are_not_dockerignored():
    ignore = [line.strip() for line in (REPO / ".dockerignore").read_text().splitlines()
              if line.strip() and not line.startswith("#")]
    assert ignore[0] == "**", ".dockerignore starts from nothing and lets in what the image needs"
    allowed = [p[1:].rstrip("/") for p in ignore if p.startswith("!")]
    for word, args in _dockerfile():
        if word != "COPY" or args.startswith("--from"):
            continue
        *sources, _dest = args.split()
        for src in sources:
            assert (REPO / src).exists(), f"COPY {src}: no such file in the repo"
            assert any(src.rstrip("/") == a or src.startswith(a + "/") for a in allowed), \
                f"COPY {src}: excluded by .dockerignore"


# ------------------------------------------------------------------ compose


@pytest.mark.parametrize("name", COMPOSE_FILES)
def test_compose_mounts_only_files_in_the_repo(name):
    doc = _compose(name)
    mounts = 0
    for svc_name, svc in doc["services"].items():
        for vol in svc.get("volumes", []):
            src = vol.split(":")[0] if isinstance(vol, str) else vol["source"]
            assert src.startswith("."), f"{svc_name}: mount a repo file, not {src!r}"
            assert "$" not in src
            assert (DEPLOY / src).exists(), f"{name}: {svc_name} mounts {src}, which is not in the repo"
            mounts += 1
    assert mounts


def test_compose_pins_images_to_the_zenoh_release_of_the_wheel():
    doc = _compose("docker-compose.yml")
    services = doc["services"]
    assert set(services) >= {"router", "slopemap", "ros2-bridge"}
    version = _zenoh_version()
    assert services["router"]["image"] == f"eclipse/zenoh:{version}"
    bridge = services["ros2-bridge"]["image"]
    major_minor = ".".join(version.split(".")[:2])
    assert re.fullmatch(rf"eclipse/zenoh-bridge-ros2dds:{re.escape(major_minor)}\.\d+", bridge), bridge
    assert services["slopemap"]["build"]["context"] == ".."
    assert (DEPLOY / services["slopemap"]["build"]["context"] / services["slopemap"]["build"]["dockerfile"]).is_file()
    for svc in services.values():
        assert svc.get("network_mode") == "host"  # DDS discovery, and the router reachable by the fleet
    # every config a command names is mounted at that path
    for svc_name, svc in services.items():
        cmd = svc.get("command") or []
        if "-c" in cmd:
            path = cmd[cmd.index("-c") + 1]
            assert any(v.split(":")[1] == path for v in svc["volumes"]), f"{svc_name}: {path} not mounted"


def test_secure_overlay_replaces_every_plain_config():
    plain = _compose("docker-compose.yml")["services"]
    secure = _compose("docker-compose.secure.yml")["services"]
    assert set(secure) == set(plain)
    for name, svc in secure.items():
        targets = {v.split(":")[1]: v.split(":")[0] for v in svc["volumes"]}
        assert targets.get("/etc/slopemap/certs") == "./certs"
        for vol in plain[name].get("volumes", []):
            src, target = vol.split(":")[:2]
            if src.endswith(".json5"):
                assert target in targets and "/secure/" in targets[target], f"{name}: {target} stays plain"


# ------------------------------------------------------------------ zenoh configs


@pytest.mark.parametrize("rel", ZENOH_CONFIGS)
def test_zenoh_configs_are_accepted_by_zenoh(rel):
    conf = zenoh.Config.from_file(str(DEPLOY / rel))
    assert json.loads(conf.get_json("mode")) in ("peer", "client", "router")
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is (rel == "zenoh/peer.json5")


def test_image_config_validates_and_points_at_the_mounted_zenoh_config():
    loaded = load(file=str(DEPLOY / "slopemap.toml"), environ={})
    assert loaded.config.zenoh.config_file == "/etc/slopemap/zenoh.json5"
    assert loaded.config.keys.ns == KeysSection().ns


def test_routers_store_the_tiles_of_every_namespace_in_memory():
    for rel in ("zenoh/router.json5", "zenoh/secure/router.json5"):
        storages = _zconf(rel, "plugins/storage_manager/storages")
        (storage,) = storages.values()
        assert storage["key_expr"] == "*/slope_map/tile/**"
        assert storage["volume"] in ("memory", {"id": "memory"})
        assert _zconf(rel, "plugins_loading/enabled") is True
        assert _zconf(rel, "mode") == "router"


@pytest.mark.parametrize("rel", ["zenoh/bridge-ros2dds.json5", "zenoh/secure/bridge-ros2dds.json5"])
def test_vehicle_bridge_carries_exactly_the_service_topics(rel):
    keys = load(file=str(DEPLOY / "slopemap.toml"), environ={}).config.keys
    resolved = keys.resolved()
    ros2 = _zconf(rel, "plugins/ros2dds")
    ns = ros2["namespace"].strip("/")
    assert ns == keys.ns, "the bridge's namespace is the service's keys.ns"

    def topic(key: str) -> str:  # bridge: ROS 2 /a/b <-> key <ns>/a/b
        assert key.startswith(ns + "/")
        return key[len(ns):]

    allow = ros2["allow"]
    assert allow["publishers"] == [topic(resolved["cloud"]), topic(resolved["pose"])]
    assert allow["subscribers"] == [topic(resolved[k]) for k in ("costmap", "grid_map", "speed_mask", "speed_filter_info")]
    for kind in ("service_servers", "service_clients", "action_servers", "action_clients"):
        assert allow[kind] == []
    assert "deny" not in ros2


def _nav2_params() -> dict:
    text = (DEPLOY / "README.md").read_text(encoding="utf-8")
    section = text[text.index("## Nav2"):]
    block = section[section.index("```yaml\n") + len("```yaml\n"):]
    return YAML(typ="safe").load(block[:block.index("```")])


def test_nav2_params_read_the_service_topics_as_the_vehicle_bridge_names_them():
    cfg = load(file=str(DEPLOY / "slopemap.toml"), environ={}).config
    resolved = cfg.keys.resolved()

    def topic(key: str) -> str:  # the vehicle bridge's namespace is keys.ns
        return key[len(cfg.keys.ns):]

    params = _nav2_params()
    costmap = params["global_costmap"]["global_costmap"]["ros__parameters"]
    layer = costmap[costmap["plugins"][0]]
    assert layer["plugin"] == "nav2_costmap_2d::StaticLayer"
    assert layer["map_topic"] == topic(resolved["costmap"])
    assert costmap["global_frame"] == cfg.input.map_frame
    assert costmap["robot_base_frame"] == cfg.input.vehicle_frame
    assert costmap["resolution"] == cfg.core.grid.resolution_m
    assert costmap["width"] <= cfg.core.grid.size_m and costmap["track_unknown_space"] is True
    speed = costmap[costmap["filters"][0]]
    assert speed["plugin"] == "nav2_costmap_2d::SpeedFilter"
    assert speed["filter_info_topic"] == topic(resolved["speed_filter_info"])
    # the mask topic is not in Nav2's params: the filter info names it
    assert speed_mask_topic(cfg) == topic(resolved["speed_mask"])
    assert params["controller_server"]["ros__parameters"]["speed_limit_topic"] == speed["speed_limit_topic"]


def test_operator_bridge_shows_every_vehicle_read_only():
    ros2 = _zconf("zenoh/bridge-ros2dds-operator.json5", "plugins/ros2dds")
    assert ros2["namespace"] == "/"
    assert ros2["allow"]["publishers"] == []
    subs = [re.compile(p) for p in ros2["allow"]["subscribers"]]
    for t in ("/robot/slope_map/costmap", "/truck2/slope_map/grid_map", "/robot/slope_map/speed_mask",
              "/truck2/slope_map/speed_filter_info"):
        assert any(p.fullmatch(t) for p in subs), t
    assert not any(p.fullmatch("/robot/ground_cloud") for p in subs)


def test_secure_configs_use_mutual_tls_only():
    for rel in ("zenoh/secure/router.json5", "zenoh/secure/slopemap.json5", "zenoh/secure/bridge-ros2dds.json5"):
        tls = _zconf(rel, "transport/link/tls")
        assert tls["enable_mtls"] is True
        assert tls["root_ca_certificate"] == "/etc/slopemap/certs/ca.pem"
        assert _zconf(rel, "transport/link/protocols") == ["tls"]
        side = "listen" if rel.endswith("router.json5") else "connect"
        for ep in _zconf(rel, f"{side}/endpoints"):
            assert ep.startswith("tls/")
        assert tls[f"{side}_certificate"].startswith("/etc/slopemap/certs/")
        assert tls[f"{side}_private_key"].endswith("-key.pem")
    assert _zconf("zenoh/secure/slopemap.json5", "transport/link/tls/connect_certificate").endswith("/slopemap.pem")
    assert _zconf("zenoh/secure/bridge-ros2dds.json5",
                  "transport/link/tls/connect_certificate").endswith("/perception.pem")


def test_secure_router_policy_names_the_service_keys():
    keys = KeysSection().resolved()
    acl = _zconf("zenoh/secure/router.json5", "access_control")
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"]: s for s in acl["subjects"]}
    granted: dict[str, set[str]] = {}
    for policy in acl["policies"]:
        for subject in policy["subjects"]:
            for rule in policy["rules"]:
                r = rules[rule]
                if r["permission"] == "allow" and "ingress" in r["flows"] and "put" in r["messages"]:
                    granted.setdefault(subject, set()).update(r["key_exprs"])
    assert subjects["slopemap"]["cert_common_names"] == ["slopemap"]
    assert subjects["perception"]["cert_common_names"] == ["perception"]
    assert granted["slopemap"] == {keys["tile_prefix"].rsplit("/", 1)[0] + "/**"}
    assert granted["perception"] == {keys["cloud"], keys["pose"]}
    assert "anyone" not in granted, "an arbitrary certificate holder may not put anything"


# ------------------------------------------------------------------ certificates


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")
def test_make_certs_issues_one_cert_per_identity_and_keeps_the_ca_on_renewal(tmp_path):
    script = DEPLOY / "certs" / "make-certs.sh"
    subprocess.run(["bash", str(script), "-o", str(tmp_path), "-d", "2"], check=True, capture_output=True)
    ca = (tmp_path / "ca.pem").read_bytes()
    for name in ("router", "slopemap", "perception"):
        cert = tmp_path / f"{name}.pem"
        subprocess.run(["openssl", "verify", "-CAfile", str(tmp_path / "ca.pem"), str(cert)], check=True,
                       capture_output=True)
        subject = subprocess.run(["openssl", "x509", "-in", str(cert), "-noout", "-subject"], check=True,
                                 capture_output=True, text=True).stdout
        assert subject.strip().endswith(f"CN = {name}")
        assert (tmp_path / f"{name}-key.pem").stat().st_mode & 0o077 == 0, "private keys are owner-only"
    before = (tmp_path / "slopemap.pem").read_bytes()
    subprocess.run(["bash", str(script), "-o", str(tmp_path), "slopemap"], check=True, capture_output=True)
    assert (tmp_path / "ca.pem").read_bytes() == ca
    assert (tmp_path / "slopemap.pem").read_bytes() != before


def test_certificates_and_keys_are_ignored_by_git():
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    paths = ["deploy/certs/ca-key.pem", "deploy/certs/slopemap-key.pem", "deploy/certs/router.pem"]
    result = subprocess.run(["git", "check-ignore", *paths], cwd=REPO, capture_output=True, text=True)
    assert sorted(result.stdout.split()) == sorted(paths)
    kept = subprocess.run(["git", "check-ignore", "deploy/certs/make-certs.sh"], cwd=REPO, capture_output=True)
    assert kept.returncode == 1, "the script itself is tracked"


def test_the_image_configs_commented_raw_cloud_example_loads_as_a_raw_source_with_obstacles(tmp_path):
    text = (DEPLOY / "slopemap.toml").read_text(encoding="utf-8")
    example = text[text.index("# [[input.clouds]]"):]
    uncommented = "\n".join(line[2:] if line.startswith("# ") else line.lstrip("#") for line in example.splitlines())
    path = tmp_path / "raw.toml"
    path.write_text(text[: text.index("# [[input.clouds]]")] + uncommented + "\n", encoding="utf-8")
    cfg = load(file=str(path), environ={}).config
    (source,) = cfg.input.clouds
    assert source.kind == "raw" and source.frame == "lidar" and source.extrinsic is not None
    assert cfg.core.obstacles.enabled and cfg.core.obstacles.in_cost
