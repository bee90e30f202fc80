"""What the layout tests share: two runs' metrics compared bit for bit, whatever computed them."""
from __future__ import annotations

import numpy as np

from study.trainers import packing


def assert_same(got: dict, alone: dict, rows: slice = slice(None)) -> None:
    """Every metric array of ``got`` equals rows ``rows`` of ``alone`` bit for bit (series to their length)."""
    part = packing.select_agents(alone, rows, len(alone["returns"]))
    assert set(got) == set(part)
    for key in got:
        if key == "wall_seconds":
            continue
        a, b = np.asarray(got[key]), np.asarray(part[key])
        assert a.shape == b.shape, key
        differs = ~((a == b) | (np.isnan(a) & np.isnan(b))) if a.dtype.kind == "f" else a != b
        assert not differs.any(), f"{key} differs (first at {np.argwhere(differs)[0]})"
