"""What every benchmark report states about where it ran, and where the shared data sets live."""

from __future__ import annotations

import os
import platform
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def shared_data() -> Path:
    """``$KNEE_SHARED_DATA`` or ``<repo>/../shared/data`` (absent on most machines: callers skip)."""
    env = os.environ.get("KNEE_SHARED_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine() -> str:
    """One line: core count, CPU model, OS and architecture."""
    return f"{os.cpu_count()} CPU(s) (nproc), {cpu_model()}, {platform.system()} {platform.machine()}"
