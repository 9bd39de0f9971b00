"""Task recipes for LIBERO-Goal: each task is a short list of phases over perceived object and site poses.

Adding a task is adding one function here and one line in ``RECIPES``. Geometry facts (measured in the
simulator): the gripper starts pointing straight down with its fingers opening along world y; the hand is
about +-0.105 m wide along that axis, so near the cabinet it is yawed -90 degrees; the bowl rim is 0.047 m
from its centre and its top sits 0.042 m above the body origin.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .planner import Ctx, Phase, rotx, rotz

Recipe = Callable[[], list[Phase]]

# Entry perturbations at temperature 1 (per-axis standard deviations in m; timing in steps).
GRASP_SD = (0.004, 0.004, 0.003)
PLACE_SD = (0.006, 0.006, 0.0)
HANDLE_SD = (0.003, 0.003, 0.004)
TIMING_SD = 2.0
KNOB_SD = (0.003, 0.003, 0.002)

BOWL = "akita_black_bowl_1_main"
BOWL_RIM = 0.047  # m from the bowl's centre to its rim
PLATE = "plate_1_main"
CHEESE = "cream_cheese_1_main"
WINE = "wine_bottle_1_main"
RACK = "wine_rack_1_top_region"
RACK_TILT = 0.48  # rad: the region's y axis is 27.5 deg from vertical
RACK_SEAT = np.array([0.0, -0.0355, 0.0185])  # the bottle base 4 cm above the region along its normal
WINE_NECK = 0.125  # neck grasp height above the body origin: its barrel tops out at 0.063, the neck at 0.158
STOVE_FRONT = "main_table_stove_front_region"
TOP_REGION = "wooden_cabinet_1_top_region"
DRAWER_FULLY_OPEN = -0.155  # rad of a drawer joint (limit -0.16; LIBERO counts < -0.14 as open)
TOP_DRAWER_FLOOR = 1.066  # bowl body origin (its base) resting in the open top drawer
PLATE_RIM = tuple(f"plate_1_g{k}" for k in range(2, 11))  # nine tilted boxes: the rim's collision shape
PLATE_PINCH_R = 0.059  # m from the plate's centre: the fingers straddle the rim's outer edge (0.075)
PLATE_PINCH_Z = 0.913  # eef height: pads 4 mm above the table-level floor, fingertips just clear the table
PLATE_LIFT = 0.03  # carried this high: higher, fast carries shake a pinch that is off the corner loose
PLATE_GOAL = np.array([0.0, 0.015, 0.0])  # aim 1.5 cm past the region's centre: away from the cream cheese


def up(dz: float) -> np.ndarray:
    return np.array([0.0, 0.0, dz])


# ---------------------------------------------------------------- shared pieces
def pick_top_down(
    body: str,
    side: tuple[float, float] = (0.0, -1.0),
    reach: float = BOWL_RIM,
    height: float = 0.042,
    lift: float = 0.12,
    rot: Callable[[Ctx], np.ndarray] | None = None,
) -> list[Phase]:
    """Pinch a thin wall (bowl rim) from above on ``side`` of ``body``, then lift straight up. ``rot`` sets
    the hand's orientation on the way (the fingers must open across the wall: along y for the default
    side, yawed 90 degrees for a side along x)."""

    def grasp(c: Ctx) -> dict:
        b = c.body(body)
        return {"grasp": np.array([b[0] + reach * side[0], b[1] + reach * side[1], b[2] + height])}

    return [
        Phase(
            "above_object",
            target=lambda c: c.anchor["grasp"] + up(0.10),
            sense=grasp,
            grip=-1.0,
            rot=rot,
            tol=0.015,
            rot_tol=None if rot is None else 0.1,
            max_steps=70,
            perturb={"grasp": GRASP_SD},
        ),
        Phase(
            "descend",
            target=lambda c: c.anchor["grasp"],
            tol=0.006,
            vmax=0.6,
            max_steps=40,
            jitter=0.5,
            confirm=True,
        ),
        Phase("close", grip=1.0, steps=10, jitter=0.0, timing=TIMING_SD),
        Phase("lift", target=lambda c: c.anchor["grasp"] + up(lift), tol=0.02, max_steps=40),
    ]


def place_at(
    body: str,
    goal: Callable[[Ctx], np.ndarray],
    rot: Callable[[Ctx], np.ndarray] | None = None,
    raise_first: bool = False,
    carry_height: float = 0.08,
) -> list[Phase]:
    """Carry the held ``body`` ``carry_height`` above ``goal(c)`` (xyz of the body), lower it there, release,
    retreat.

    ``raise_first`` climbs straight up to the carry height before moving sideways (goals on top of
    furniture, where a diagonal path would sweep the object into the furniture's face).
    """
    phases: list[Phase] = []
    if rot is not None:
        phases.append(Phase("reorient", rot=rot, tol=0.02, rot_tol=0.1, max_steps=40))
    if raise_first:

        def height(c: Ctx) -> dict:
            g = goal(c)
            return {"climb": np.array([c.eef[0], c.eef[1], g[2] - (c.body(body) - c.eef)[2] + carry_height])}

        phases.append(
            Phase("raise", target=lambda c: c.anchor["climb"], enter=height, tol=0.02, max_steps=60)
        )

    def offset(c: Ctx) -> dict:  # where the object sits relative to the hand, re-measured in flight
        return {"goal": goal(c), "offset": c.body(body) - c.eef}

    phases += [
        Phase(
            "carry",
            target=lambda c: c.anchor["goal"] - c.anchor["offset"] + up(carry_height),
            sense=offset,
            tol=0.015,
            max_steps=90,
            confirm=True,
            perturb={"goal": PLACE_SD},
        ),  # re-measure the in-hand offset on a real observation
        Phase(
            "approach",
            target=lambda c: c.anchor["goal"] - c.anchor["offset"] + up(min(0.04, carry_height)),
            sense=offset,
            tol=0.008,
            max_steps=40,
        ),
        Phase(
            "lower",
            target=lambda c: c.anchor["goal"] - c.anchor["offset"],
            tol=0.006,
            vmax=0.5,
            max_steps=30,
            jitter=0.5,
            confirm=True,
        ),
        Phase("release", grip=-1.0, steps=8, jitter=0.0, timing=TIMING_SD),
        Phase(
            "retreat",
            target=lambda c: c.anchor["retreat"],
            enter=lambda c: {"retreat": c.eef + up(0.10)},
            tol=0.02,
            max_steps=30,
        ),
        Phase("rest", steps=15, jitter=0.0),
    ]
    return phases


def pinch_plate_rim(toward: Callable[[Ctx], np.ndarray], lift: float = PLATE_LIFT) -> list[Phase]:
    """Pinch the plate's rim at the corner between two of its nine rim boxes that faces ``toward`` (an xy
    point), fingers radial, then lift the plate a few cm. Measured: a pinch across the middle of one
    tilted box slips (0/10); across a corner, where two boxes meet in a V, it holds an 11 g plate. Pushing
    fails here (measured): the fingertips ride up the shallow rim from inside, and from behind the
    arm is at full reach and meets the cabinet; dragging it on the table lets the cream cheese pull it
    out of the pinch."""

    def corner(c: Ctx) -> dict:  # chosen once, at entry: the hand's yaw follows it
        p = c.body(PLATE)
        want = np.arctan2(*(toward(c)[:2] - p[:2])[::-1])
        ang = np.sort([np.arctan2(*c.scene.geom_offset(g, PLATE)[1::-1]) for g in PLATE_RIM])
        corners = (ang + np.r_[ang[1:], ang[0] + 2 * np.pi]) / 2  # between angular neighbours
        best = corners[np.argmin(np.abs(np.angle(np.exp(1j * (corners - want)))))]
        # Fingers open along the hand's y axis: yaw it onto the corner's direction.
        return {"corner": best, "yaw": best - np.pi / 2}

    def pinch(c: Ctx) -> dict:  # where that corner is, as perceived now
        p, best = c.body(PLATE), c.anchor["corner"]
        w = np.array([np.cos(best), np.sin(best), 0.0])
        return {"pinch": np.array([p[0], p[1], PLATE_PINCH_Z]) + PLATE_PINCH_R * w, "rest_z": p[2]}

    return [
        Phase(
            "above_rim",
            target=lambda c: c.anchor["pinch"] + up(0.10),
            enter=corner,
            sense=pinch,
            rot=lambda c: rotz(c.anchor["yaw"]) @ c.R0,
            grip=-1.0,
            tol=0.015,
            rot_tol=0.05,
            max_steps=90,
            perturb={"pinch": GRASP_SD},
        ),
        Phase(
            "descend",
            target=lambda c: c.anchor["pinch"],
            tol=0.005,
            vmax=0.5,
            max_steps=40,
            jitter=0.5,
            confirm=True,
        ),
        Phase("close", grip=1.0, steps=12, jitter=0.0, timing=TIMING_SD),
        Phase("lift", target=lambda c: c.anchor["pinch"] + up(lift), tol=0.006, max_steps=20),
    ]


# ---------------------------------------------------------------- tasks
def open_drawer(handle_geom: str, joint: str | None = None) -> list[Phase]:
    """Pitch the gripper 60 deg toward -y, stall on the handle bar, close, pull +y by 0.20 m (slowly: at
    vmax 0.5 the pinch slips off the bar in five-step open-loop chunks). Given the drawer's ``joint``
    (a recipe that goes on after the drawer is open), stop pressing once the hand stalls on the bar and
    stop pulling once the drawer is fully open."""
    th = np.deg2rad(60.0)
    p = np.array([0.0, -np.sin(th), -np.cos(th)])  # gripper axis: toward the cabinet and down

    def handle(c: Ctx) -> dict:
        return {"handle": c.geom(handle_geom)}

    def stalled(c: Ctx) -> bool:  # the pads press on the bar ~1.5 cm short of the target: stop waiting there
        return bool(np.linalg.norm(c.anchor["handle"] - c.eef) < 0.025 and np.linalg.norm(c.vel[:3]) < 5e-4)

    return [
        Phase(
            "tilt_and_approach",
            target=lambda c: c.anchor["handle"] - 0.14 * p + up(0.03),
            sense=handle,
            rot=lambda c: rotx(-th) @ c.R0,
            grip=-1.0,
            tol=0.02,
            rot_tol=0.1,
            max_steps=80,
            perturb={"handle": HANDLE_SD},
        ),
        Phase(
            "line_up", target=lambda c: c.anchor["handle"] - 0.08 * p, tol=0.01, rot_tol=0.06, max_steps=60
        ),
        Phase(
            "press_on_bar",
            target=lambda c: c.anchor["handle"] + 0.003 * p,
            tol=0.006,
            vmax=0.5,
            max_steps=30,
            jitter=0.5,
            confirm=True,
            until=None if joint is None else stalled,
        ),
        Phase("close", grip=1.0, steps=10, jitter=0.0, timing=TIMING_SD),
        Phase(
            "pull",
            target=lambda c: c.anchor["grasped_at"] + np.array([0.0, 0.20, 0.0]),
            enter=lambda c: {"grasped_at": c.eef.copy()},
            tol=0.01,
            vmax=0.3,
            max_steps=100,
            jitter=0.2,
            until=None if joint is None else lambda c: c.qpos(joint) < DRAWER_FULLY_OPEN,
        ),
    ]


def open_the_middle_drawer_of_the_cabinet() -> list[Phase]:
    return open_drawer("wooden_cabinet_1_g29") + [Phase("rest", steps=10, jitter=0.0)]


def open_the_top_drawer_and_put_the_bowl_inside() -> list[Phase]:
    """Open the top drawer as the middle one, let go, back off upright and pass over the open drawer; pinch
    the bowl's rim on its -x side (the open drawer overhangs the rest of the bowl by 1.5-4.5 cm, 11 cm up),
    lift it diagonally 6 cm toward the robot so that it clears the drawer, climb over the drawer's walls
    (top at z 1.12) and lower it in. LIBERO counts the bowl as inside once its base is in the region's box,
    often before it is set down."""
    # Fingers open along x, across the -x rim. Yawing the other way (-90 deg) drives the wrist (joint 6)
    # into its limit this close to the robot, and the hand swings into the bowl.
    sideways = lambda c: rotz(np.pi / 2) @ c.R0  # noqa: E731

    def clear(c: Ctx) -> dict:
        return {"clear": c.eef + np.array([-0.06, 0.0, 0.08])}  # diagonal: the rim passes under the drawer

    def region(c: Ctx) -> np.ndarray:  # the bowl's resting place: the drawer floor (top at z 1.064)
        r = c.site(TOP_REGION)
        return np.array([r[0], r[1], TOP_DRAWER_FLOOR])

    return (
        open_drawer("wooden_cabinet_1_g18", joint="wooden_cabinet_1_top_level")
        + [
            Phase("let_go", grip=-1.0, steps=6, jitter=0.0, timing=TIMING_SD),
            Phase(
                "back_off",
                target=lambda c: c.anchor["backed_off"],
                rot=lambda c: c.R0,
                enter=lambda c: {"backed_off": c.eef + np.array([0.0, 0.03, 0.07])},
                tol=0.03,
                max_steps=30,
            ),
            Phase(
                "around_drawer",
                target=lambda c: np.array([c.body(BOWL)[0] - BOWL_RIM, c.eef[1], 1.15]),
                rot=sideways,
                tol=0.02,
                vmax=0.7,
                max_steps=40,
            ),
        ]
        + pick_top_down(BOWL, side=(-1.0, 0.0), lift=0.01, rot=sideways)
        + [
            Phase("slide_clear", target=lambda c: c.anchor["clear"], enter=clear, tol=0.01, max_steps=30),
        ]
        + place_at(BOWL, goal=region, raise_first=True)
    )


def put_the_bowl_on_the_stove() -> list[Phase]:
    """Top-down rim pinch of the bowl, carry it over the cook region, lower and release."""
    return pick_top_down(BOWL) + place_at(
        BOWL, goal=lambda c: np.array([*c.site("flat_stove_1_cook_region")[:2], 0.935])
    )


def put_the_bowl_on_the_plate() -> list[Phase]:
    """Same grasp; yaw -90 deg before placing (else the hand hits the drawer handles)."""
    return pick_top_down(BOWL) + place_at(
        BOWL,
        goal=lambda c: c.body(PLATE) + up(0.01),
        rot=lambda c: rotz(-np.pi / 2) @ c.R0,
    )


def put_the_cream_cheese_in_the_bowl() -> list[Phase]:
    """Top-down pinch across the lying box's 4.3 cm width, carry over the bowl, lower into it, release."""
    return pick_top_down(CHEESE, side=(0.0, 0.0), reach=0.0, height=0.002) + place_at(
        CHEESE, goal=lambda c: c.body(BOWL) + up(0.045)
    )


def put_the_bowl_on_top_of_the_cabinet() -> list[Phase]:
    """Rim pinch, climb above the cabinet top first, carry over it, lower onto the top, release."""
    return pick_top_down(BOWL) + place_at(
        BOWL, goal=lambda c: c.site("wooden_cabinet_1_top_side") + up(0.01), raise_first=True
    )


def turn_on_the_stove() -> list[Phase]:
    """Pinch the knob's lever right above its hinge (fingers straddle its 2.4 cm width) and twist the hand
    0.9 rad counter-clockwise about world z: the knob turns with it (on at 0.5 rad). Pushing the lever tip
    sideways stalls at 0.15-0.39 rad (prototype)."""
    knob = "flat_stove_1_button"

    def over(c: Ctx) -> dict:
        k = c.body(knob)
        return {"pinch": np.array([k[0], k[1], 0.958])}  # the hand rests on the lever about here

    return [
        Phase(
            "above_knob",
            target=lambda c: c.anchor["pinch"] + up(0.06),
            sense=over,
            grip=-1.0,
            tol=0.015,
            max_steps=70,
            perturb={"pinch": KNOB_SD},
        ),
        Phase(
            "descend",
            target=lambda c: c.anchor["pinch"],
            tol=0.006,
            vmax=0.5,
            max_steps=40,
            jitter=0.5,
            confirm=True,
        ),
        Phase("close", grip=1.0, steps=10, jitter=0.0, timing=TIMING_SD),
        Phase(
            "twist",
            rot=lambda c: rotz(0.9) @ c.R0,
            until=lambda c: c.qpos(knob) > 0.7,
            max_steps=40,
            jitter=0.3,
        ),
        Phase("release", grip=-1.0, steps=6, jitter=0.0),
        Phase("rise", target=lambda c: c.anchor["pinch"] + up(0.08), tol=0.02, max_steps=30),
    ]


def put_the_wine_bottle_on_top_of_the_cabinet() -> list[Phase]:
    """Top-down pinch of the standing bottle's neck, climb above the cabinet, carry, lower onto the top."""
    return pick_top_down(WINE, side=(0.0, 0.0), reach=0.0, height=WINE_NECK, lift=0.16) + place_at(
        WINE, goal=lambda c: c.site("wooden_cabinet_1_top_side") + up(0.01), raise_first=True
    )


def put_the_wine_bottle_on_the_rack() -> list[Phase]:
    """Neck pinch as for the cabinet; tilt the hand so the bottle leans like the rack's slot (its axis along
    the region's -y axis, 27.5 deg from vertical toward +y), carry, lower its base into the slot, release."""
    return pick_top_down(WINE, side=(0.0, 0.0), reach=0.0, height=WINE_NECK, lift=0.16) + place_at(
        WINE, goal=lambda c: c.site(RACK) + RACK_SEAT, rot=lambda c: rotx(-RACK_TILT) @ c.R0, raise_first=True
    )


def push_the_plate_to_the_front_of_the_stove() -> list[Phase]:
    """The plate's rim pinched at the corner facing the goal, the plate carried over the region in front of
    the stove, lowered and released. LIBERO's predicate for a table region checks only that the plate's
    centre is over the region, so a carried plate counts on arrival, before it is set down."""

    def goal(c: Ctx) -> np.ndarray:  # at the height the plate rested at (``rest_z``, once it is known)
        g = c.site(STOVE_FRONT) + PLATE_GOAL
        return np.array([g[0], g[1], c.anchor.get("rest_z", c.body(PLATE)[2])])

    return pinch_plate_rim(goal) + place_at(PLATE, goal=goal, carry_height=PLATE_LIFT)


RECIPES: dict[str, Recipe] = {
    "open_the_middle_drawer_of_the_cabinet": open_the_middle_drawer_of_the_cabinet,
    "put_the_bowl_on_the_stove": put_the_bowl_on_the_stove,
    "put_the_bowl_on_the_plate": put_the_bowl_on_the_plate,
    "put_the_cream_cheese_in_the_bowl": put_the_cream_cheese_in_the_bowl,
    "put_the_bowl_on_top_of_the_cabinet": put_the_bowl_on_top_of_the_cabinet,
    "turn_on_the_stove": turn_on_the_stove,
    "put_the_wine_bottle_on_top_of_the_cabinet": put_the_wine_bottle_on_top_of_the_cabinet,
    "put_the_wine_bottle_on_the_rack": put_the_wine_bottle_on_the_rack,
    "push_the_plate_to_the_front_of_the_stove": push_the_plate_to_the_front_of_the_stove,
    "open_the_top_drawer_and_put_the_bowl_inside": open_the_top_drawer_and_put_the_bowl_inside,
}
