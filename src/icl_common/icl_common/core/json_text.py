"""JSON text from outside the process, without rclpy: :func:`loads` turns every way ``json.loads``
can fail into one error type that names the message.

Any publisher on the domain can send a plan, a ``/sim/state`` document or a status: bad JSON, an
integer of more digits than Python converts (a plain ``ValueError``), nesting deep enough for a
``RecursionError``, or no text at all. Every reader of such a message goes through here, so a
callback catches one exception and stays total.
"""
from __future__ import annotations

import json
from typing import Any


def loads(text: Any, what: str, error: type[ValueError] = ValueError) -> Any:
    """``json.loads(text)``; a non-str, invalid JSON or too deep nesting raises ``error`` naming ``what``."""
    if not isinstance(text, str):
        raise error(f"{what} must be JSON text, got {type(text).__name__}")
    try:
        return json.loads(text)
    except ValueError as problem:  # json.JSONDecodeError, or int()'s digit limit
        raise error(f"{what} is not valid JSON: {problem}") from None
    except RecursionError:
        raise error(f"{what} JSON is nested too deeply") from None
