"""Plans: the parser's output and the task verifier's input (format fixed in DESIGN.md).

``{"text": str, "subtasks": [{"verb", "object", "receptacle", "relation"}], "stages": [str]}``:
``text`` is the instruction as the user wrote it; ``stages[k]`` is the canonical text of the
first k+1 subtasks (the paper's Table II), rendered from the subtasks (see :meth:`Plan.stages`).
Reading a plan ignores ``stages``: they are always derived. Plans are equal (and hash) by their
subtasks, so a curriculum stage is identified by its structure, not by a string.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Sequence

from icl_common.core import json_text

from icl_instruction_node.core.subtasks import (  # re-exported: plans and subtasks are imported from here
    MOTION_ACTIONS,
    RELATIONS,
    SUBTASK_TYPES,
    Fill,
    Find,
    Goto,
    InstructionError,
    Open,
    Pick,
    Place,
    Pour,
    StateView,
    Subtask,
    SwitchOn,
    TakeOut,
    Wash,
    WorldView,
)

__all__ = ["MAX_JSON_LENGTH", "MAX_SUBTASKS", "MAX_TEXT_LENGTH", "MOTION_ACTIONS", "RELATIONS", "SUBTASK_TYPES",
           "Fill", "Find", "Goto", "InstructionError", "Open", "Pick", "Place", "Plan", "Pour", "StateView", "Subtask",
           "SwitchOn", "TakeOut", "Wash", "WorldView", "check_json_length"]

#: Longest instruction, and so plan text, accepted (characters).
MAX_TEXT_LENGTH = 1000
#: Most subtasks a plan may have (the paper's longest has 4): every plan within it renders its
#: stages in fewer than :data:`MAX_TEXT_LENGTH` characters.
MAX_SUBTASKS = 16
#: Longest plan JSON read (characters); the largest plan within the caps above is about 14,000.
MAX_JSON_LENGTH = 32_768


def check_json_length(text: str, what: str = "plan") -> None:
    """Refuse plan JSON longer than :data:`MAX_JSON_LENGTH` before it is parsed."""
    if len(text) > MAX_JSON_LENGTH:
        raise InstructionError(f"{what} JSON too long: {len(text)} characters; the limit is {MAX_JSON_LENGTH}")


def _check_subtask_count(count: int) -> None:
    if count > MAX_SUBTASKS:
        raise InstructionError(f"a plan has at most {MAX_SUBTASKS} subtasks; this one has {count}")


@dataclass(frozen=True, eq=False)
class Plan:
    """An instruction split into subtasks, with its cumulative curriculum stages.

    ``complete`` is False for a curriculum stage cut from a longer plan (:meth:`stage`): its text
    is a prefix of that plan's, so its last clause gets no "and". It is not part of the JSON: a
    stage read back is a complete plan ("and" is a stop word, so the model reads the same tokens).
    """

    text: str
    subtasks: tuple[Subtask, ...]
    complete: bool = True

    def __post_init__(self) -> None:
        if not self.subtasks:
            raise InstructionError("a plan needs at least one subtask")
        _check_subtask_count(len(self.subtasks))

    def __eq__(self, other: object) -> bool:
        return self.subtasks == other.subtasks if isinstance(other, Plan) else NotImplemented

    def __hash__(self) -> int:
        return hash(self.subtasks)

    @classmethod
    def of(cls, subtasks: Sequence[Subtask], complete: bool = True) -> Plan:
        """A plan with no text of its own: its text is its rendering (:attr:`model_text`)."""
        plan = cls("", tuple(subtasks), complete)
        return cls(plan.model_text, plan.subtasks, complete)

    @cached_property
    def stages(self) -> tuple[str, ...]:
        """Stage k: the surfaces of subtasks 0..k joined by ", "; the last stage of a complete
        plan of three or more clauses says ", and " before its last one, so every stage is a
        prefix of the next (Table II: "find the bread, take it, go to the fridge, and place the
        bread inside")."""
        clauses = [s.surface(previous) for previous, s in zip((None, *self.subtasks), self.subtasks)]
        stages = [", ".join(clauses[: k + 1]) for k in range(len(clauses))]
        if self.complete and len(clauses) >= 3:
            stages[-1] = f"{stages[-2]}, and {clauses[-1]}"
        return tuple(stages)

    @property
    def model_text(self) -> str:
        """The text the MDQN reads for this plan: its last stage."""
        return self.stages[-1]

    @property
    def n_stages(self) -> int:
        """How many curriculum stages (= subtasks) the plan has."""
        return len(self.subtasks)

    @property
    def action_ids(self) -> tuple[int, ...]:
        """The action ids the plan uses (sorted): the motions and what its subtasks need. The rest
        of its head (ids below :attr:`n_actions` it does not use) is masked: never explored,
        never chosen, never a bootstrap target."""
        return tuple(sorted(MOTION_ACTIONS.union(*(s.actions for s in self.subtasks))))

    @property
    def n_actions(self) -> int:
        """How many actions (ids 0..n-1) the plan uses: 1 + the highest id it needs, i.e. the 3
        motions, +1 (pick up) if it picks, +1 (place) if it places: 3, 4, 4, 5 for Table II; a
        Table I verb takes it to its own id + 1 (open 6, switch on 7, fill 8, pour 9, wash 10).

        The head grows only when a stage needs the action: in stage 3 (find, take, go to) a place
        action could only fail the episode, and with it random exploration ends most stage-3
        episodes before the robot reaches the receptacle.
        """
        return 1 + self.action_ids[-1]

    @property
    def picks(self) -> frozenset[str]:
        """Objects the plan picks up (picking up any other fails it)."""
        return frozenset().union(*(s.picks for s in self.subtasks))

    @property
    def places(self) -> frozenset[tuple[str, str]]:
        """``(object, receptacle)`` placements the plan makes (any other placement fails it)."""
        return frozenset().union(*(s.places for s in self.subtasks))

    @property
    def pours(self) -> frozenset[tuple[str, str]]:
        """``(source, target)`` pours the plan makes (pouring into any other target fails it)."""
        return frozenset().union(*(s.pours for s in self.subtasks))

    @property
    def opens(self) -> frozenset[str]:
        """Objects the plan opens (they start closed)."""
        return frozenset().union(*(s.opens for s in self.subtasks))

    @property
    def washes(self) -> frozenset[str]:
        """Objects the plan washes (they start dirty)."""
        return frozenset().union(*(s.washes for s in self.subtasks))

    def stage(self, k: int) -> Plan:
        """The plan of curriculum stage ``k`` (0-based): its first k+1 subtasks, text ``stages[k]``."""
        if not 0 <= k < self.n_stages:
            raise InstructionError(f"stage {k} out of range; this plan has stages 0..{self.n_stages - 1}")
        return Plan.of(self.subtasks[: k + 1], self.complete and k == self.n_stages - 1)

    def retarget(self, target: str) -> Plan:
        """The plan with its first-named object replaced by ``target`` in every subtask, its text
        rendered from them ("find the bread, take it" -> "find the vase, take it"); itself when
        ``target`` is that object already. A subtask that cannot take ``target`` raises
        :class:`InstructionError`."""
        old = self.subtasks[0].object
        if target == old:
            return self
        return Plan.of([s.retarget(old, target) for s in self.subtasks], self.complete)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able form of DESIGN.md."""
        return {"text": self.text, "subtasks": [s.to_dict() for s in self.subtasks], "stages": list(self.stages)}

    def to_json(self) -> str:
        """The plan as a JSON string (what ``/instruction/stages`` carries)."""
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Plan:
        """Build a plan from its JSON-able form (``stages`` is ignored: it is derived); bad fields,
        a text over :data:`MAX_TEXT_LENGTH` or over :data:`MAX_SUBTASKS` subtasks raise
        :class:`InstructionError`."""
        if not isinstance(data, dict):
            raise InstructionError(f"a plan must be a JSON object, got {type(data).__name__}")
        try:
            text, subtasks = str(data["text"]), data["subtasks"]
            if len(text) > MAX_TEXT_LENGTH:
                raise InstructionError(f"plan text too long: {len(text)} characters; the limit is {MAX_TEXT_LENGTH}")
            _check_subtask_count(len(subtasks))
            return cls(text, tuple(Subtask.from_dict(s) for s in subtasks))
        except (KeyError, TypeError) as error:
            raise InstructionError(f"malformed plan: missing or bad field {error}") from None

    @classmethod
    def from_json(cls, text: str) -> Plan:
        """Parse a plan from JSON; JSON over :data:`MAX_JSON_LENGTH`, invalid JSON or fields raise
        :class:`InstructionError`."""
        return cls.from_dict(plan_json_object(text))


def plan_json_object(text: Any) -> Any:
    """The parsed JSON of a plan message, its length checked first (:func:`check_json_length`);
    every failure is an :class:`InstructionError`. Readers of messages that extend the plan JSON
    (the sim's ``TaskRequest``) start here too, so the same bounds hold for them."""
    if not isinstance(text, str):
        raise InstructionError(f"a plan must be JSON text, got {type(text).__name__}")
    check_json_length(text)
    return json_text.loads(text, "plan", InstructionError)
