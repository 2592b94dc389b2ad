"""json_default: numpy values, sets, read-only mappings and paths become JSON; others are named."""

from __future__ import annotations

import json
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pytest

from himemvln.core.jsonable import json_default


def test_what_the_layers_write_becomes_json() -> None:
    data = {
        "similarity": np.float32(0.5),
        "count": np.int64(3),
        "ok": np.bool_(True),
        "views": np.arange(4, dtype=np.int16).reshape(2, 2),
        "ids": {7},
        "labels": MappingProxyType({"1": "door"}),
        "file": Path("runs") / "a.json",
    }
    assert json.loads(json.dumps(data, default=json_default)) == {
        "similarity": 0.5,
        "count": 3,
        "ok": True,
        "views": [[0, 1], [2, 3]],
        "ids": [7],
        "labels": {"1": "door"},
        "file": str(Path("runs") / "a.json"),
    }


def test_anything_else_is_named() -> None:
    with pytest.raises(TypeError, match="object is not JSON serialisable"):
        json.dumps({"x": object()}, default=json_default)
