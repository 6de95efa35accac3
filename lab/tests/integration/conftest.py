"""The lab's integration tests run the service as the service's own integration tests do: with the
helpers of ``tests/integration/svc.py`` (a free loopback port, a child process's environment)."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "tests" / "integration"))
