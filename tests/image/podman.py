"""podman for the image tests: the offline base, the build, and containers of the image.

No image registry is reachable where these tests run, so the base is built from Debian's packages
(``debootstrap --variant=minbase`` with python3, its venv and pip), imported once and kept for the
next run; ``IMAGE_BASE`` names another (an official Python slim image, where a registry is
reachable). Every podman call reads ``containers.conf`` beside this file.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CONF = Path(__file__).resolve().parent / "containers.conf"
LOCAL_BASE = "localhost/slopemap-base:bookworm"
IMAGE = "localhost/slopemap:image-test"
DEBIAN_MIRROR = os.environ.get("DEBIAN_MIRROR", "http://deb.debian.org/debian")
HOST_CA = Path("/etc/ssl/certs/ca-certificates.crt")


def podman(*args: str, timeout_s: float = 120.0, check: bool = True) -> subprocess.CompletedProcess:
    env = {**os.environ, "CONTAINERS_CONF": str(CONF)}
    run = subprocess.run(["podman", *args], capture_output=True, text=True, timeout=timeout_s, env=env)
    if check and run.returncode != 0:
        raise AssertionError(f"podman {' '.join(args)}: exit {run.returncode}\n{run.stdout}\n{run.stderr}")
    return run


def missing_tools() -> list[str]:
    return [t for t in ("podman", "runc") if shutil.which(t) is None]


def ensure_local_base() -> str:
    """The offline base image, built with debootstrap when missing; its name."""
    if podman("image", "exists", LOCAL_BASE, check=False).returncode == 0:
        return LOCAL_BASE
    if shutil.which("debootstrap") is None:
        raise AssertionError("no base image and no debootstrap to build one (apt-get install debootstrap)")
    with tempfile.TemporaryDirectory(prefix="slopemap-base-", dir="/var/tmp") as tmp:
        rootfs = Path(tmp) / "rootfs"
        subprocess.run(["debootstrap", "--variant=minbase", "--include=python3,python3-pip,python3-venv,ca-certificates",
                        "bookworm", str(rootfs), DEBIAN_MIRROR], check=True, capture_output=True, timeout=900)
        for cache in ("var/cache/apt/archives", "var/lib/apt/lists"):  # what a container never needs
            shutil.rmtree(rootfs / cache, ignore_errors=True)
        tar = subprocess.Popen(["tar", "-C", str(rootfs), "-c", "."], stdout=subprocess.PIPE)
        env = {**os.environ, "CONTAINERS_CONF": str(CONF)}
        subprocess.run(["podman", "import", "-", LOCAL_BASE], stdin=tar.stdout, check=True, capture_output=True,
                       env=env, timeout=300)
        tar.wait(60)
    return LOCAL_BASE


def image_id(image: str = IMAGE) -> str | None:
    run = podman("image", "inspect", image, "--format", "{{.Id}}", check=False)
    return run.stdout.strip() or None if run.returncode == 0 else None


def build(base: str) -> float:
    """Build the image from the repository's Dockerfile; the seconds it took. The previous build's
    image goes (its layers stay while the new build uses them), so runs on one machine do not pile
    up images."""
    args = ["build", "--format", "docker", "--network", "host", "--build-arg", f"BASE={base}", "-t", IMAGE]
    if HOST_CA.is_file():  # the package index is reached through the host's certificate authorities
        args += ["-v", f"{HOST_CA}:{HOST_CA}:ro"]
    previous = image_id()
    started = time.monotonic()
    podman(*args, str(REPO), timeout_s=1200)
    took = time.monotonic() - started
    if previous is not None and previous != image_id():
        podman("rmi", previous, check=False)
    return took


def size_bytes(image: str = IMAGE) -> int:
    return int(podman("image", "inspect", image, "--format", "{{.Size}}").stdout.strip())


class Container:
    """``podman run -d`` of the image, the way the README runs it: the image's own user, a read-only
    root file system with a tmpfs /tmp, the host's (loopback) network; removed on :meth:`remove`."""

    def __init__(self, name: str, env: dict[str, str], *args: str, image: str = IMAGE) -> None:
        self.name = name
        podman("rm", "-f", name, check=False)
        flags = ["--read-only", "--tmpfs", "/tmp", "--network", "host", "--name", name,
                 "--health-interval", "disable"]  # the check runs when asked: no systemd timer here
        for key, value in env.items():
            flags += ["-e", f"{key}={value}"]
        self.started = time.monotonic()
        podman("run", "-d", *flags, image, *args)

    def logs(self) -> str:
        run = podman("logs", self.name, check=False)
        return run.stdout + run.stderr

    def state(self) -> str:
        return podman("inspect", self.name, "--format", "{{.State.Status}}", check=False).stdout.strip()

    def exit_code(self) -> int | None:
        out = podman("inspect", self.name, "--format", "{{.State.ExitCode}}", check=False).stdout.strip()
        return int(out) if out.lstrip("-").isdigit() else None

    def remove(self) -> None:
        podman("rm", "-f", "-t", "2", self.name, check=False)
