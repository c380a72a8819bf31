"""Text tables and metrics.json for a run."""
from __future__ import annotations

import json
from pathlib import Path

from exo_metrics.accumulator import INDICES

HEADINGS = {"rmse": "RMSE rad", "iae": "IAE rad s", "ise": "ISE rad2 s", "iau": "IAU N m s",
            "max_abs_error": "max|e| rad", "tv_u": "TV(u) N m/s"}


def metrics_table(joints: dict) -> str:
    """A fixed-width table, one row per joint, one column per index."""
    width = 13
    lines = ["joint ".ljust(7) + "".join(HEADINGS[i].rjust(width) for i in INDICES)]
    for joint, values in joints.items():
        lines.append(joint.ljust(7) + "".join(f"{values[i]:{width}.5g}" for i in INDICES))
    return "\n".join(lines)


def write_metrics_json(out_dir: Path, document: dict) -> Path:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / "metrics.json"
    path.write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    return path
