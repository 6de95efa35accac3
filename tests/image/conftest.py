"""The image tests (``make image-test``) use the integration tests' helpers for loopback sessions and
clouds; they are kept out of ``make test`` (``norecursedirs``), since they build a container image."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "integration"))
