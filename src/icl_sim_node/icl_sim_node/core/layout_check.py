"""Is every supported instruction solvable in a layout? A cheap check with the world's own rules.

:func:`solving_poses` finds, with :meth:`KitchenWorld.transition` and :meth:`KitchenWorld.in_reach`
(the rules an agent and the oracle live by), one pose for each step an instruction can need:

* every object: a pose from which it is visible and within reach, hand empty (``find X``, ``go to X``);
* every pickable X: a pose from which ``pick`` takes X, hand empty, nothing placed (``take it``);
* every pickable X and receptacle R: a pose from which ``place`` puts X on R while holding X,
  nothing placed (``go to R``: R is then visible and within reach, and ``place it in/on R``).

Why that suffices, for the templates find X / go to X / find X, take it / ... , go to R, place it
in/on R from every free pose (where the episode's start rule lets one start): the free floor is one
4-connected region (a generated layout's validation checks it) and moving or turning never fails,
so the robot can walk to any pose holding anything. Walking to X's pick pose completes "find X" on
arrival (pick only takes what is visible); the pick there is the plan's own pick; walking on to the
(X, R) pose completes "go to R" and the place there is the plan's own place, so no step fails the
episode. A shorter template is a prefix of a longer one and is solved by a prefix of its actions.
Hiding the held object changes the view, which is why the place pose is checked per (X, R).
"""
from __future__ import annotations

from typing import Callable, Iterator

from icl_instruction_node.core.catalogue import PICKABLE, RECEPTACLES, can_hold

from icl_sim_node.core.layout_grid import HEADING_STEPS, Cell
from icl_sim_node.core.tasks import start_state
from icl_sim_node.core.world import Action, KitchenWorld, Pose, WorldState


def _facing(world: KitchenWorld, targets: list[Cell]) -> Iterator[Pose]:
    """Poses on a free cell beside one of ``targets``, facing it; then every free pose."""
    free = set(world.free_cells())
    for x, y in targets:
        for heading, (dx, dy) in enumerate(HEADING_STEPS):
            if (x - dx, y - dy) in free:
                yield Pose(x - dx, y - dy, heading)
    yield from world.free_poses()


def _targets(world: KitchenWorld, name: str, placing: bool = False) -> list[Cell]:
    """The cells to face for ``name``: an item's cell, the place cell of a receptacle one places
    on, else every cell of its footprint."""
    layout = world.layout
    if name in layout.item_cells:
        return [layout.item_cells[name]]
    if placing and name != "fridge":
        return [layout.place_cell(name)]
    return [(x, y) for x0, y0, x1, y1 in layout.furniture[name] for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)]


def _find_pose(world: KitchenWorld, targets: list[Cell], works: Callable[[Pose], bool]) -> Pose | None:
    return next((pose for pose in _facing(world, targets) if works(pose)), None)


def solving_poses(world: KitchenWorld) -> dict[tuple[str, ...], Pose]:
    """One pose per step kind (see the module docstring): keys ``("reach", X)``, ``("pick", X)``
    and ``("place", X, R)``; a step with no pose is a ``ValueError`` naming the layout and it."""
    poses: dict[tuple[str, ...], Pose] = {}
    missing: list[str] = []

    def find(key: tuple[str, ...], targets: list[Cell], works: Callable[[Pose], bool], what: str) -> None:
        pose = _find_pose(world, targets, works)
        if pose is None:
            missing.append(what)
        else:
            poses[key] = pose

    for name in world.objects:
        find(("reach", name), _targets(world, name), lambda p, n=name: world.in_reach(n, start_state(None, p)),
             f"the {name} is within reach from no pose")
    for item in (name for name in PICKABLE if name in world.objects):
        find(("pick", item), _targets(world, item),
             lambda p, i=item: world.transition(start_state(None, p), Action.PICK)[1].object == i,
             f"no pose picks up the {item}")
        for receptacle in (name for name in RECEPTACLES if name in world.objects and can_hold(name, item)):
            find(("place", item, receptacle), _targets(world, receptacle, placing=True),
                 lambda p, i=item, r=receptacle: world.transition(WorldState(p, i), Action.PLACE)[1].receptacle == r,
                 f"no pose places the {item} on the {receptacle}")
    if missing:
        raise ValueError(f"layout {world.layout.name!r} is not solvable: {'; '.join(missing)}")
    return poses

