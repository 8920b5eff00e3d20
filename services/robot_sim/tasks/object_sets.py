"""Object sets of the sim tasks: ``"seen"`` (the tasks' own objects, the only ones any data source draws) and
``"unseen"`` (held-out shapes and colours, for the unseen-objects evaluation, the paper's Table IV analogue).

``unseen`` keeps each episode's layout (the same seed places the objects where ``seen`` does) and swaps the
manipulated object (the pick_place block, the open_box toy) for one of the task's ``UNSEEN_SHAPES`` in one of
``UNSEEN_COLOURS``, drawn by seed. Held out from every training source:

* colours: every primitive, chest and mat of the broad-ego scene (HB) takes a colour of
  ``training.data.generate.hb_scene.COLOURS``; the tasks (R, HT sources) use their fixed seen colours; the floor is
  drawn from [0.2, 0.6]^3, the table from five tones, the avatar's skin from five tones. The held-out colours are
  at least 0.35 (RGB, Euclidean) from all of these and outside the floor's cube (``tests/robot_sim`` checks it);
* shapes: HB draws boxes (half extents x 15-25, y 20-45, z 15-30 mm), upright cylinders and spheres; the tasks
  use 40 x 90 x 40 mm boxes. pick_place's held-out shapes are an elliptic pebble (an ellipsoid) and a hexagonal
  bar (a hexagonal prism lying on a face, a convex mesh); open_box's is a held-out size, a 110 mm long bar (the
  pebble and the hexagonal bar sit in the hand 1-2 cm off where the box does, which the 45 mm place tolerance
  of open_box's pad, reached from the higher lift out of the box, does not absorb: the expert then solved 5 of 8
  seeds with the hexagonal bar, 3 of 8 with a pebble, 8 of 8 with the long bar).

Every held-out shape keeps the seen object's half height and lies along its local y axis like the seen bar, so the
scripted expert (which lifts and places by that half height and grasps across the long axis) still solves them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

OBJECT_SETS = ("seen", "unseen")
UNSEEN_COLOURS: dict[str, tuple[float, float, float]] = {
    "cyan": (0.05, 0.8, 0.85), "magenta": (0.9, 0.05, 0.9), "lime": (0.55, 0.95, 0.05)}


@dataclass(frozen=True)
class Shape:
    """A held-out object: ``kind`` "box" (``half`` = half extents), "ellipsoid" (semi-axes) or "hex_prism" (half
    width across the corners, half length along y, half height = apothem)."""

    name: str
    word: str  # how an instruction names it
    kind: str
    half: tuple[float, float, float]


PEBBLE = Shape("pebble", "pebble", "ellipsoid", (0.024, 0.05, 0.02))
HEX_BAR = Shape("hex_bar", "hexagonal bar", "hex_prism", (0.02 * 2 / np.sqrt(3), 0.045, 0.02))
LONG_BAR = Shape("long_bar", "long bar", "box", (0.02, 0.055, 0.02))
UNSEEN_SHAPES: dict[str, tuple[Shape, ...]] = {"pick_place": (PEBBLE, HEX_BAR), "open_box": (LONG_BAR,)}


def check_object_set(objects: str) -> str:
    """``objects`` if it names an object set; ValueError naming the field and the valid sets otherwise."""
    if objects not in OBJECT_SETS:
        raise ValueError(f"objects: unknown object set {objects!r}; valid: {', '.join(OBJECT_SETS)}")
    return objects


def hex_prism_vertices(half: tuple[float, float, float]) -> np.ndarray:
    """The 12 vertices of a hexagonal prism along y lying on a face: flat faces at z = +-half[2]."""
    apothem, length = half[2], half[1]
    r = 2 * apothem / np.sqrt(3)  # circumradius
    ang = np.radians(np.arange(6) * 60.0)
    ring = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)  # corners at 0 and 180 deg: flat top and bottom
    return np.array([(x, y, z) for y in (-length, length) for x, z in ring], float)


@dataclass(frozen=True)
class Look:
    """What one unseen episode shows: which of the task's shapes in which colour."""

    shape: int  # index into UNSEEN_SHAPES[task]
    colour: str
    word: str

    @property
    def rgba(self) -> tuple[float, float, float, float]:
        return (*UNSEEN_COLOURS[self.colour], 1.0)

    def describe(self) -> str:
        return f"{self.colour} {self.word}"


def draw_look(rng: np.random.Generator, task: str) -> Look:
    """The unseen episode's shape and colour (drawn after the layout, so a seed keeps its layout)."""
    shapes = UNSEEN_SHAPES[task]
    shape = int(rng.integers(len(shapes)))
    names = list(UNSEEN_COLOURS)
    return Look(shape, names[int(rng.integers(len(names)))], shapes[shape].word)
