"""The array types of the core's signatures."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeAlias

import numpy.typing as npt

#: a vector of floats, as a sequence or a numpy array (a state, an input, a position)
Vector: TypeAlias = Sequence[float] | npt.NDArray[Any]
#: a vector of numbers or of CasADi expressions (the dynamics and the APF fields are written once for both)
AnyVector: TypeAlias = Sequence[Any] | npt.NDArray[Any]
