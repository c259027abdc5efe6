"""What every benchmark shares: the machine it ran on, and its JSON written safely."""
from __future__ import annotations

import json
import os
import pathlib
import platform
import sys

import numpy as np


def machine_info() -> dict:
    info = {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "numpy": np.__version__,
    }
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu"] = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import psutil

        info["memory_gb"] = round(psutil.virtual_memory().total / 2**30, 1)
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    except ImportError:
        pass
    try:
        import rigidseg

        info["rigidseg"] = rigidseg.__version__
    except Exception:  # noqa: BLE001 - informational only
        pass
    return info


def write_json(path, data) -> pathlib.Path:
    """Write ``data`` as JSON under a temporary name, then rename it to ``path`` (an
    interrupted run leaves no complete-looking result); returns the path."""
    from rigidseg.atomic import atomic_file

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path, "w") as fh:
        json.dump(data, fh, indent=1)
    return path


def events_per_frame(seg) -> float:
    """Split and merge events of a time-varying result per frame, from the first frame
    whose window is full on (frame 0's build-up and the whole-sequence stage's refine
    events are not changes of the grouping)."""
    w = seg.params.window
    frames = [e for e in seg.events if e.get("type") in ("split", "merge") and e.get("reason") in ("static", "moving")
              and e.get("frame", 0) >= 1] if seg.params.time_varying_method == "global-merge" else \
        [e for e in seg.events if e.get("type") in ("split", "merge") and e.get("frame", 0) >= 1]
    return len(frames) / max(1, len(seg) - w)
