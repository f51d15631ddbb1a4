"""The web app's one error: a 4xx answer naming the field, the value and what was wrong."""

from __future__ import annotations

import math
from typing import Any

from pbd_model.errors import PbdError

__all__ = ["ApiError"]


class ApiError(PbdError):
    """Answered as `{"error": {"field", "value", "message"}, **extra}` with `status`."""

    def __init__(self, status: int, field: str, value: Any, message: str, **extra: Any):
        super().__init__(f"{field}={value!r}: {message}")
        self.status = status
        self.field = field
        self.value = value
        self.message = message
        self.extra = extra

    def body(self) -> dict[str, Any]:
        value = self.value
        if not isinstance(value, str | int | float | bool | type(None)):
            value = repr(value)[:200]
        elif isinstance(value, str):
            value = value[:200]
        elif isinstance(value, float) and not math.isfinite(value):
            value = repr(value)  # JSON has no NaN / Infinity
        return {"error": {"field": self.field, "value": value, "message": self.message}, **self.extra}
