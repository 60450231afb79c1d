"""Plans: the parser's output and the task verifier's input (format fixed in DESIGN.md).

``{"text": str, "subtasks": [{"verb", "object", "receptacle", "relation"}], "stages": [str]}``
where ``stages[k]`` is the cumulative text of the first k+1 subtasks (the paper's Table II).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from icl_instruction_node.catalogue import ALL_OBJECTS, PICKABLE, RECEPTACLES

VERBS: tuple[str, ...] = ("find", "pick", "goto", "place")
RELATIONS: tuple[str, ...] = ("in", "on")


class InstructionError(ValueError):
    """An instruction or plan the world cannot carry out; the message names the bad part."""


@dataclass(frozen=True)
class Subtask:
    """One step of a plan: ``find``/``goto`` an object, ``pick`` it, ``place`` it in/on a receptacle."""

    verb: str
    object: str
    receptacle: str | None = None
    relation: str | None = None

    def __post_init__(self) -> None:
        if self.verb not in VERBS:
            raise InstructionError(f"unsupported verb {self.verb!r}; supported: {', '.join(VERBS)}")
        allowed = PICKABLE if self.verb in ("pick", "place") else ALL_OBJECTS
        if self.object not in allowed:
            raise InstructionError(
                f"unsupported object {self.object!r} for {self.verb!r}; supported: {', '.join(allowed)}"
            )
        if self.verb == "place":
            if self.receptacle not in RECEPTACLES:
                raise InstructionError(
                    f"unsupported receptacle {self.receptacle!r}; supported: {', '.join(RECEPTACLES)}"
                )
            if self.relation not in RELATIONS:
                raise InstructionError(f"unsupported relation {self.relation!r}; supported: {', '.join(RELATIONS)}")
        elif self.receptacle is not None or self.relation is not None:
            raise InstructionError(f"verb {self.verb!r} takes no receptacle or relation")

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able form of DESIGN.md."""
        return {"verb": self.verb, "object": self.object, "receptacle": self.receptacle, "relation": self.relation}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Subtask":
        """Build a subtask from its JSON-able form; bad fields raise :class:`InstructionError`."""
        try:
            return cls(data["verb"], data["object"], data.get("receptacle"), data.get("relation"))
        except (KeyError, TypeError) as error:
            raise InstructionError(f"malformed subtask {data!r}: {error}") from None


@dataclass(frozen=True)
class Plan:
    """An instruction split into subtasks, with the cumulative curriculum stage texts."""

    text: str
    subtasks: tuple[Subtask, ...]
    stages: tuple[str, ...]

    def __post_init__(self) -> None:
        if not self.subtasks:
            raise InstructionError("a plan needs at least one subtask")
        if len(self.stages) != len(self.subtasks):
            raise InstructionError(
                f"a plan needs one stage text per subtask: {len(self.subtasks)} subtasks, {len(self.stages)} stages"
            )

    @property
    def n_stages(self) -> int:
        """How many curriculum stages (= subtasks) the plan has."""
        return len(self.subtasks)

    def stage(self, k: int) -> "Plan":
        """The plan of curriculum stage ``k`` (0-based): its first k+1 subtasks, text ``stages[k]``."""
        if not 0 <= k < self.n_stages:
            raise InstructionError(f"stage {k} out of range; this plan has stages 0..{self.n_stages - 1}")
        return Plan(self.stages[k], self.subtasks[: k + 1], self.stages[: k + 1])

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able form of DESIGN.md."""
        return {"text": self.text, "subtasks": [s.to_dict() for s in self.subtasks], "stages": list(self.stages)}

    def to_json(self) -> str:
        """The plan as a JSON string (what ``/instruction/stages`` carries)."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Plan":
        """Build a plan from its JSON-able form; bad fields raise :class:`InstructionError`."""
        if not isinstance(data, dict):
            raise InstructionError(f"a plan must be a JSON object, got {type(data).__name__}")
        try:
            subtasks = tuple(Subtask.from_dict(s) for s in data["subtasks"])
            return cls(str(data["text"]), subtasks, tuple(str(s) for s in data["stages"]))
        except (KeyError, TypeError) as error:
            raise InstructionError(f"malformed plan: missing or bad field {error}") from None

    @classmethod
    def from_json(cls, text: str) -> "Plan":
        """Parse a plan from JSON; invalid JSON or fields raise :class:`InstructionError`."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise InstructionError(f"plan is not valid JSON: {error}") from None
        except RecursionError:
            raise InstructionError("plan JSON is nested too deeply") from None
        return cls.from_dict(data)
