"""Text from outside the process in log lines, without rclpy: :func:`clip` keeps it short and on one line.

Instructions, plans and error messages that quote them come from any publisher on the domain; a
node logs them through :func:`clip`, so a 1 MB plan costs one short line, not a megabyte of log,
and a newline in it cannot forge a log line of its own.
"""
from __future__ import annotations

#: Characters of outside text a log line keeps.
LOG_TEXT_LIMIT = 200


def clip(text: str, limit: int = LOG_TEXT_LIMIT) -> str:
    """``text`` for a log line: its first ``limit`` characters with control and non-ASCII characters
    escaped (``\\n``, ``\\u202e``), then how many characters were left out, if any."""
    kept = "".join(c if c.isascii() and c.isprintable() else ascii(c)[1:-1] for c in text[:limit])
    return kept if len(text) <= limit else f"{kept}... ({len(text) - limit} more characters)"
