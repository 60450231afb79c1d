"""The one reader of JSON text from outside the process: every failure is the caller's error type."""
from __future__ import annotations

from typing import Any

import pytest

from icl_bringup.ros.graph_demo import _json_object
from icl_common.core.json_text import loads


class MessageError(ValueError):
    """A caller's own error type."""


@pytest.mark.parametrize(("text", "named"), [
    ("{not json", "status is not valid JSON"),
    ("[" * 100_000, "status JSON is nested too deeply"),
    ("9" * 5000, "status is not valid JSON"),  # more digits than int() converts: a plain ValueError
    (b"{}", "status must be JSON text, got bytes"),
    (None, "status must be JSON text, got NoneType"),
])
def test_every_failure_is_the_callers_error_naming_the_message(text: Any, named: str) -> None:
    with pytest.raises(MessageError, match=named):
        loads(text, "status", MessageError)


def test_good_json_parses_and_nan_stays_a_float_for_the_caller_to_bound() -> None:
    assert loads('{"a": [1, 2.5, null]}', "status") == {"a": [1, 2.5, None]}
    assert loads("NaN", "status") != loads("NaN", "status")


def test_the_demo_observer_reads_any_status_without_dying() -> None:
    assert _json_object("[" * 100_000) == {} and _json_object("[1]") == {} and _json_object('{"done": true}') == {"done": True}
