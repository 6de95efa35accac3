"""Browser tests: Debian's chromium driven by Playwright for Python.

Without a chromium on PATH (or without Playwright) the tests skip, saying why, except under
``CI=true``, where a missing browser is an error: CI must never pass by skipping them.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


def _missing(reason: str):
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"{reason}, and CI=true: the browser tests must run in CI (.ci/run installs chromium)")
    pytest.skip(reason)


@pytest.fixture(scope="module")
def browser():
    """A headless chromium (no sandbox: CI runs as root in a container). Module-scoped: Playwright's
    sync API holds an asyncio loop on the main thread while it runs, which later tests' own
    ``asyncio.run`` must not meet."""
    executable = shutil.which("chromium")
    if executable is None:
        _missing("no chromium on PATH (apt-get install -y chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("playwright is not installed (pip install -e '.[test]')")
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=executable, args=["--no-sandbox"], headless=True)
        yield b
        b.close()
