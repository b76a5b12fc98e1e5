"""Writing results as JSON/YAML: numpy scalars as plain numbers, inf and NaN as null."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    raise TypeError(f"not JSON serialisable: {type(value)}")


def clean_for_json(value: Any) -> Any:
    """JSON has no inf/nan: write them as null."""
    if isinstance(value, dict):
        return {k: clean_for_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_for_json(v) for v in value]
    if isinstance(value, (float, np.floating)) and not math.isfinite(float(value)):
        return None
    return value


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(clean_for_json(data), indent=2, default=_json_default) + "\n")
