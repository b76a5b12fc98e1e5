"""The pieces every NMEA 0183 sentence of the gateway uses: the fields of a parsed sentence
(pynmea2) as text and numbers, and the one exception for data a sentence says is not valid.
:mod:`clients.nmea.sentences` (the vessel's state and inputs) and :mod:`clients.nmea.sensors` (the
speed log and the anemometer) build on them."""

from __future__ import annotations

import math

import pynmea2


class Void(Exception):
    """A sentence that says its data is not valid (or leaves the data empty)."""


def text_of(msg: pynmea2.NMEASentence, name: str) -> str:
    """The text of field ``name`` (stripped; "" if the sentence is too short to have it)."""
    i = msg.name_to_idx[name]
    return msg.data[i].strip() if i < len(msg.data) else ""


def optional_number(msg: pynmea2.NMEASentence, name: str) -> float | None:
    """A numeric field, None if empty; a malformed or non-finite one is a ValueError (unparsable)."""
    text = text_of(msg, name)
    if not text:
        return None
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(f"{name}: {text!r} is not a finite number")
    return value


def number(msg: pynmea2.NMEASentence, name: str) -> float:
    """A numeric field that must be there (an empty one is void)."""
    value = optional_number(msg, name)
    if value is None:
        raise Void(name)
    return value


def require_valid(msg: pynmea2.NMEASentence, name: str) -> None:
    """A status field that must say A (valid); anything else is void."""
    if text_of(msg, name) != "A":
        raise Void(name)
