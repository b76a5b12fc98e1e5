"""Positions in: a body's items placed in the vessel's NED frame, from x/y or from lat/lon about
its origin (positions out: :mod:`service.views.positions`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from service.api.errors import FieldError
from twin_core.geodesy import Origin, geodetic_to_ned


def ned_positions(
    items: Sequence[Any], origin: Origin | None, collection: str, vessel_id: str
) -> tuple[list[float], list[float]]:
    """The (x, y) of each item (a Sample or TargetIn): its own x/y, or its lat/lon converted
    about ``origin`` (refused, naming the first such item, when the vessel has none)."""
    x = [it.x for it in items]
    y = [it.y for it in items]
    geo = [i for i, it in enumerate(items) if it.x is None]
    if geo:
        if origin is None:
            raise FieldError(
                422,
                f"{collection}[{geo[0]}].lat",
                f"vessel {vessel_id!r} has no origin, so lat/lon cannot be placed in its frame: register it "
                f"with an origin or PUT /v1/vessels/{vessel_id}/origin first, or send x/y",
            )
        n, e = geodetic_to_ned([items[i].lat for i in geo], [items[i].lon for i in geo], origin)
        for i, a, b in zip(geo, np.atleast_1d(n), np.atleast_1d(e), strict=True):
            x[i], y[i] = float(a), float(b)
    return x, y
