"""The built-in procedural object library: 21 household categories with human-like contact.

Sixteen *seen* categories are ContactDB's training objects and five *novel* ones are held
out, as in GRAFF. Each category is a parametric generator: a seed draws plausible
proportions (real household sizes, metres), the object is built from convex parts (hollow
vessels stay hollow in collision), settled into its natural rest pose (long tools lie
flat) and given a contact map simulated from 50 participants' use grasps on its
functional part (:mod:`graff.objects.contact`). Objects fit within 0.30 m so the arm
reaches them.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TypeVar

import numpy as np
import trimesh
from trimesh.transformations import rotation_matrix

from graff.objects.asset import ObjectAsset, Split
from graff.objects.contact import GraspStyle, make_contact_fn
from graff.objects.parts import Part, assemble, box, cylinder, hull, place, turn_to_front
from graff.objects.shapes import (
    along_x,
    arc_handle,
    box_points,
    ellipse,
    extrude,
    loop,
    regular_polygon,
    revolve,
    rounded_rect,
    settle,
    sweep,
    tool_handle,
    vessel_base,
    vessel_wall,
)

Params = dict[str, float]
Builder = Callable[[Params], list[Part]]
FloatOrArray = TypeVar("FloatOrArray", float, np.ndarray)
X_AXIS, Y_AXIS, Z_AXIS = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)


@dataclass(frozen=True)
class CategorySpec:
    """A built-in category: its split, what people hold, colour and parametric generator.

    The generator draws a design and ``scale`` enlarges it uniformly, as the GRAFF authors
    scaled the ContactDB scans (1.2x to 1.8x): a typical seen instance has the extents of
    the paper's object (:data:`PAPER_EXTENTS_CM`).

    Attributes:
        name: category name.
        split: ``"seen"`` (ContactDB training categories) or ``"novel"`` (held out).
        functional: what people hold to use the object (the parts tagged functional).
        rgba: display colour.
        ranges: generator parameters (metres, radians or ratios), each drawn uniformly
            from its (low, high) range.
        build: the object's parts, in its designed pose, from drawn parameters.
        scale: uniform factor from the design (parameters) to the object (metres).
        grasp: how simulated participants hold it (blob size and spill-over), chosen so
            the representative map covers as much of the surface as ContactDB's does.
    """

    name: str
    split: Split
    functional: str
    rgba: tuple[float, float, float, float]
    ranges: Mapping[str, tuple[float, float]]
    build: Builder
    scale: float = 1.0
    grasp: GraspStyle = field(default_factory=GraspStyle)

    def sample(self, rng: np.random.Generator) -> Params:
        """Draw the generator parameters."""
        return {key: float(rng.uniform(lo, hi)) for key, (lo, hi) in self.ranges.items()}

    def design(self, params: Params) -> list[Part]:
        """The object's parts for ``params``, scaled and settled into their stable rest pose."""
        enlarge = np.diag([self.scale, self.scale, self.scale, 1.0])
        return settle([part.moved(enlarge) for part in self.build(params)])

    def typical(self) -> Params:
        """The middle of every parameter range: the category's typical instance."""
        return {key: (lo + hi) / 2 for key, (lo, hi) in self.ranges.items()}

    def generate(self, rng: np.random.Generator) -> list[Part]:
        """Draw parameters and build the settled parts."""
        return self.design(self.sample(rng))


PAPER_EXTENTS_CM: dict[str, tuple[float, float, float]] = {
    "apple": (9.5, 8.9, 8.7),
    "cell_phone": (20.1, 6.6, 3.5),
    "cup": (14.2, 12.0, 12.0),
    "door_knob": (14.2, 10.6, 9.0),
    "flashlight": (22.4, 5.5, 5.5),
    "hammer": (28.9, 16.6, 3.4),
    "knife": (33.4, 4.9, 2.3),
    "light_bulb": (16.8, 9.5, 9.5),
    "mouse": (15.4, 8.4, 5.3),
    "mug": (18.7, 16.9, 13.4),
    "pan": (42.7, 27.2, 7.2),
    "scissors": (20.9, 12.0, 2.4),
    "stapler": (19.8, 6.7, 5.0),
    "teapot": (39.9, 24.8, 19.1),
    "toothbrush": (24.8, 3.7, 2.0),
    "toothpaste": (28.5, 7.7, 5.6),
}
"""Extents (cm, longest first) of the paper's objects: the ContactDB scans at the authors'
scales. A typical built-in instance of each seen category matches them within 15 %."""

SIZE_TOLERANCE = 0.15
"""Relative tolerance of a typical instance's extents against :data:`PAPER_EXTENTS_CM`."""

COVERAGE_TOLERANCE = 0.1
"""Largest difference in contact coverage (share of the surface with contact > 0.5) between
a category's seed-0 object and its ContactDB counterpart."""

MIN_GRIP_THICKNESS = 0.02
"""Thinnest part the hand closes on (m): the thinnest extent among the paper's objects."""

CATEGORIES: dict[str, CategorySpec] = {}
"""Built-in categories by name: 16 seen (ContactDB training set), then 5 novel."""


def _category(
    split: Split,
    functional: str,
    rgba: tuple[float, float, float],
    *,
    scale: float,
    grasp: GraspStyle,
    name: str | None = None,
    **ranges: tuple[float, float],
) -> Callable[[Builder], Builder]:
    """Register the decorated builder ``_<name>`` as category ``<name>`` (or as ``name``)."""

    def register(build: Builder) -> Builder:
        key = name or build.__name__.lstrip("_")
        rgba4 = (*rgba, 1.0)
        CATEGORIES[key] = CategorySpec(key, split, functional, rgba4, ranges, build, scale, grasp)
        return build

    return register


def _parts(name: str, meshes: list[trimesh.Trimesh], functional: bool = False) -> list[Part]:
    return [Part(name, mesh, functional) for mesh in meshes]


# ------------------------------------------------------------------ shared shapes
def _vessel(p: Params, profile: np.ndarray, count: int, held: bool = False) -> list[Part]:
    """Hollow body from the outer (radius, z) ``profile``, ``wall`` and ``base`` thick.

    ``held``: people hold the wall itself (a cup), from outside: the wall's outer half is
    the functional part and its inner half a separate, non-functional lining.
    """
    wall = p["wall"]
    if held:
        lining = vessel_wall(profile - np.array([wall / 2, 0.0]), wall / 2, count, arc_points=1)
        walls = [
            *_parts("wall", vessel_wall(profile, wall / 2, count), True),
            *_parts("lining", lining),
        ]
    else:
        walls = _parts("wall", vessel_wall(profile, wall, count))
    return [*walls, Part("base", vessel_base(profile, wall, p["base"], 3 * count))]


def _side_handle(p: Params, profile: np.ndarray, top: float, bottom: float) -> list[Part]:
    """A C-shaped handle on the +x side of a vessel between heights ``top`` and ``bottom``."""
    inset = p["wall"] / 2
    ends = [(float(np.interp(z, profile[:, 1], profile[:, 0])) - inset, z) for z in (top, bottom)]
    upper, lower = ends
    meshes = arc_handle(upper, lower, p["handle_reach"], p["handle_w"], p["handle_t"])
    return _parts("handle", meshes, functional=True)


def _long_handle(p: Params, rim_x: float, z: float) -> list[Part]:
    """A pan handle leaving the rim at x = ``rim_x``, height ``z``, rising by ``handle_tilt``."""
    meshes = tool_handle(p["handle_len"], p["handle_w"], p["handle_t"], bulge=0.04, flare=0.12)
    meshes = [place(m, (rim_x, 0.0, z), Y_AXIS, -p["handle_tilt"]) for m in meshes]
    return _parts("handle", meshes, functional=True)


def _shifted(meshes: list[trimesh.Trimesh], x: float) -> list[trimesh.Trimesh]:
    return [place(m, (x, 0.0, 0.0)) for m in meshes]


# -------------------------------------------------------------------- seen (16)
@_category(
    "seen", "body", (0.74, 0.13, 0.1), scale=1.18, grasp=GraspStyle.hand(2.15),
    radius=(0.035, 0.042), squash=(0.82, 0.95), taper=(0.0, 0.15), stem_len=(0.012, 0.02),
    stem_tilt=(0.0, 0.4),
)  # fmt: skip
def _apple(p: Params) -> list[Part]:
    r, h = p["radius"], 2 * p["radius"] * p["squash"]
    phi = np.linspace(0.0, np.pi, 11)
    z = h / 2 * (1 - np.cos(phi))
    radii = r * np.sin(phi) * (1 + p["taper"] * (z / h - 0.5))
    radii = np.maximum(radii, np.where(z < h / 2, 0.35 * r, 0.3 * r))  # flat bottom and top
    stem_at = (0.0, 0.0, h + p["stem_len"] / 2 - 0.004)
    stem = place(cylinder(0.0022, p["stem_len"], 8), stem_at, Y_AXIS, p["stem_tilt"])
    return [Part("body", revolve(np.column_stack([radii, z]), 32), True), Part("stem", stem)]


@_category(
    "seen", "body", (0.16, 0.16, 0.18), scale=1.3, grasp=GraspStyle.hand(2.0),
    length=(0.145, 0.165), width=(0.047, 0.054), thickness=(0.025, 0.029), corner=(0.006, 0.01),
)  # fmt: skip
def _cell_phone(p: Params) -> list[Part]:
    outline = rounded_rect(p["length"], p["width"], p["corner"])
    return [Part("body", extrude(outline, 0.0, p["thickness"]), True)]


@_category(
    "seen", "wall", (0.35, 0.6, 0.85), scale=1.45, grasp=GraspStyle.hand(1.5),
    height=(0.09, 0.11), radius=(0.037, 0.043), bottom_ratio=(0.72, 0.85),
    wall=(0.0025, 0.0035), base=(0.004, 0.006),
)  # fmt: skip
def _cup(p: Params) -> list[Part]:
    profile = np.array([[p["radius"] * p["bottom_ratio"], 0.0], [p["radius"], p["height"]]])
    return _vessel(p, profile, count=12, held=True)


@_category(
    "seen", "knob", (0.78, 0.62, 0.3), scale=1.7, grasp=GraspStyle.hand(3.5, bleed=1.0),
    rose_r=(0.026, 0.032), rose_t=(0.008, 0.012), neck_r=(0.008, 0.011),
    neck_len=(0.035, 0.045), knob_r=(0.026, 0.031), knob_h=(0.03, 0.04),
)  # fmt: skip
def _door_knob(p: Params) -> list[Part]:
    rose_r, rose_t, neck_r = p["rose_r"], p["rose_t"], p["neck_r"]
    neck_top = rose_t + p["neck_len"]
    rose = revolve(np.array([[rose_r, 0.0], [rose_r, 0.5 * rose_t], [0.8 * rose_r, rose_t]]))
    neck = revolve(
        np.array([[neck_r, rose_t - 0.002], [neck_r, neck_top - 0.004], [1.4 * neck_r, neck_top]])
    )
    phi = np.linspace(0.15 * np.pi, 0.85 * np.pi, 8)
    profile = np.column_stack(
        [p["knob_r"] * np.sin(phi), neck_top + p["knob_h"] / 2 * (1 - np.cos(phi))]
    )
    return [Part("rose", rose), Part("neck", neck), Part("knob", revolve(profile, 32), True)]


@_category(
    "seen", "barrel", (0.2, 0.22, 0.25), scale=1.38, grasp=GraspStyle.hand(2.0),
    length=(0.14, 0.18), body_r=(0.012, 0.015), head_ratio=(1.3, 1.6), head_len=(0.035, 0.05),
    tail_len=(0.01, 0.015),
)  # fmt: skip
def _flashlight(p: Params) -> list[Part]:
    length, r, tail = p["length"], p["body_r"], p["tail_len"]
    head_r, neck = r * p["head_ratio"], length - p["head_len"]
    circle = ellipse(2 * r, 2 * r, 16)
    head = regular_polygon(8, head_r)  # flats stop it rolling
    return [
        *_parts("tail", along_x([0.0, tail], regular_polygon(8, 1.08 * r))),
        *_parts("barrel", along_x([tail - 0.002, neck], circle), True),
        *_parts(
            "head",
            along_x([neck - 0.002, neck + 0.5 * p["head_len"], length], [circle, head, head]),
        ),
        *_parts(
            "lens", along_x([length - 0.001, length + 0.002], ellipse(1.7 * head_r, 1.7 * head_r))
        ),
        Part("switch", place(box((0.012, 0.008, 0.006)), (neck - 0.02, 0.0, r))),
    ]


@_category(
    "seen", "handle", (0.55, 0.38, 0.22), scale=1.1, grasp=GraspStyle.hand(1.7),
    handle_len=(0.23, 0.27), handle_w=(0.026, 0.032), handle_t=(0.025, 0.029),
    head_len=(0.14, 0.16), head_size=(0.028, 0.032),
)  # fmt: skip
def _hammer(p: Params) -> list[Part]:
    s, head_len = p["head_size"], p["head_len"]
    handle = tool_handle(p["handle_len"], p["handle_w"], p["handle_t"], bulge=0.06, flare=0.18)
    face = sweep(np.array([[0, -0.016, 0], [0, -0.42 * head_len, 0]]), regular_polygon(8, s / 2))
    root, bend = (
        box_points((s, 0.001, s), (0, 0.016, 0)),
        box_points((0.7 * s, 0.001, 0.8 * s), (0.004, 0.035, 0)),
    )
    tip = box_points((0.25 * s, 0.001, 0.6 * s), (0.013, 0.58 * head_len, 0))
    return [
        *_parts("handle", handle, True),
        Part("head", box((1.15 * s, 0.034, s))),
        *_parts("face", face),
        Part("claw", hull(np.vstack([root, bend]))),
        Part("claw", hull(np.vstack([bend, tip]))),
    ]


@_category(
    "seen", "handle", (0.25, 0.2, 0.18), scale=1.2, grasp=GraspStyle.hand(3.5, bleed=1.0),
    handle_len=(0.12, 0.14), blade_len=(0.14, 0.17), blade_w=(0.03, 0.045),
    handle_w=(0.022, 0.026), handle_t=(0.015, 0.019), blade_t=(0.0018, 0.0025),
)  # fmt: skip
def _knife(p: Params) -> list[Part]:
    length, w, t = p["blade_len"], p["blade_w"], p["blade_t"]
    spine = 0.3 * p["handle_w"]
    outline = np.array([
        [0.0, spine], [0.0, spine - w], [-0.55 * length, spine - 0.95 * w],
        [-0.85 * length, spine - 0.55 * w], [-length, spine - 0.05 * w], [-length, spine],
    ])  # fmt: skip
    bolster = along_x([-0.008, 0.003], rounded_rect(0.9 * p["handle_w"], 0.8 * p["handle_t"]))
    handle = tool_handle(p["handle_len"], p["handle_w"], p["handle_t"], 3, bulge=0.06, flare=0.1)
    blade = Part("blade", extrude(outline, -t / 2, t / 2))
    return [blade, *_parts("bolster", bolster), *_parts("handle", handle, True)]


@_category(
    "seen", "glass bulb", (0.95, 0.93, 0.8), scale=1.6, grasp=GraspStyle.hand(1.4),
    glass_r=(0.028, 0.032), neck_len=(0.025, 0.035), base_r=(0.0125, 0.014),
    base_h=(0.022, 0.026),
)  # fmt: skip
def _light_bulb(p: Params) -> list[Part]:
    br, bh, gr = p["base_r"], p["base_h"], p["glass_r"]
    step = (bh - 0.004) / 4
    threads = [
        revolve(np.array([[0.9 * br, z], [br, z + step / 2], [0.9 * br, z + step]]))
        for z in 0.004 + step * np.arange(4)
    ]
    neck_top = bh + p["neck_len"]
    centre = neck_top + 0.55 * gr
    phi = np.linspace(0.0, 0.78 * np.pi, 10)
    return [
        Part("tip", revolve(np.array([[0.75 * br, 0.0], [0.92 * br, 0.004]]))),
        *_parts("screw", threads),
        Part("neck", revolve(np.array([[0.95 * br, bh - 0.001], [0.6 * gr, neck_top]]))),
        Part(
            "glass",
            revolve(np.column_stack([gr * np.sin(phi), centre + gr * np.cos(phi)]), 32),
            True,
        ),
    ]


@_category(
    "seen", "body", (0.85, 0.85, 0.87), scale=1.3, grasp=GraspStyle.hand(1.5),
    length=(0.1, 0.12), width=(0.058, 0.066), height=(0.034, 0.04), hump=(0.08, 0.15),
)  # fmt: skip
def _mouse(p: Params) -> list[Part]:
    length, height, peak = p["length"], p["height"], p["hump"] * p["length"]

    def top(x: FloatOrArray) -> FloatOrArray:  # height of the dome's crest line
        return height * (1 - 0.5 * ((x - peak) / (length / 2)) ** 2)

    a = np.linspace(0.0, 2 * np.pi, 28, endpoint=False)
    x, y = length / 2 * np.cos(a), p["width"] / 2 * np.sin(a) * (1 + 0.1 * np.cos(a))
    side = 0.45 * height
    points = [np.column_stack([x, y, np.full_like(x, z)]) for z in (0.0, 0.8 * side)]
    for f in (0.97, 0.85, 0.65, 0.4, 0.15):
        xf = peak + f * (x - peak) * np.where(x > peak, 1.0, 1.15)
        points.append(np.column_stack([xf, f * y, side + (top(xf) - side) * np.sqrt(1 - f**2)]))
    wheel_x = -0.25 * length
    wheel = place(cylinder(0.009, 0.006, 16), (wheel_x, 0, top(wheel_x) - 0.006), X_AXIS, np.pi / 2)
    return [Part("body", hull(np.vstack(points)), True), Part("wheel", wheel)]


@_category(
    "seen", "handle", (0.9, 0.88, 0.82), scale=1.6, grasp=GraspStyle.hand(2.0),
    height=(0.095, 0.11), radius=(0.038, 0.043), wall=(0.0035, 0.0045), base=(0.005, 0.007),
    taper=(0.0, 0.08), handle_reach=(0.032, 0.037), handle_w=(0.012, 0.016),
    handle_t=(0.009, 0.011),
)  # fmt: skip
def _mug(p: Params) -> list[Part]:
    r, h = p["radius"], p["height"]
    profile = np.array([[r, 0.0], [r * (1 + p["taper"]), h]])
    return [*_vessel(p, profile, count=12), *_side_handle(p, profile, 0.8 * h, 0.22 * h)]


@_category(
    "seen", "handle", (0.18, 0.18, 0.2), scale=1.58, grasp=GraspStyle.hand(1.8),
    radius=(0.082, 0.09), depth=(0.027, 0.034), bottom_ratio=(0.75, 0.85), wall=(0.003, 0.004),
    base=(0.004, 0.005), handle_len=(0.105, 0.12), handle_tilt=(0.08, 0.14),
    handle_w=(0.022, 0.026), handle_t=(0.012, 0.015),
)  # fmt: skip
def _pan(p: Params) -> list[Part]:
    r, depth = p["radius"], p["depth"]
    profile = np.array([[r * p["bottom_ratio"], 0.0], [r, depth]])
    handle = _long_handle(p, r - p["wall"], depth - 0.6 * p["handle_t"])
    return [*_vessel(p, profile, count=12), *handle]


@_category(
    "seen", "finger loops", (0.85, 0.3, 0.25), scale=1.3, grasp=GraspStyle.hand(1.5),
    blade_len=(0.085, 0.105), blade_w=(0.01, 0.014), loop_rx=(0.02, 0.024),
    loop_ry=(0.016, 0.02), shank_len=(0.02, 0.03), opening=(0.15, 0.3),
    thickness=(0.016, 0.02),
)  # fmt: skip
def _scissors(p: Params) -> list[Part]:
    t, rx, ry, length = p["thickness"], p["loop_rx"], p["loop_ry"], p["blade_len"]
    parts = [Part("pivot", place(cylinder(0.004, 0.0065, 12), (0.0, 0.0, 0.0033)))]
    for side in (1.0, -1.0):  # each lever: a blade and the finger loop opposite it
        z0 = 0.0 if side > 0 else 0.0026  # one blade lies on the other
        outline = np.array(
            [[0.01, 0.0], [0.01, -side * p["blade_w"]], [-length, -side * 0.0015], [-length, 0.0]]
        )
        centre = np.array([p["shank_len"] + rx, side * (ry + 0.005), t / 2])
        shank = sweep(
            np.array([[0.004, side * 0.002, t / 2], centre - (rx - 0.002, 0, 0)]),
            rounded_rect(0.006, 0.8 * t),
        )
        lever = [
            Part("blade", extrude(outline, z0, z0 + 0.0026)),
            *_parts("handle", shank, True),
            *_parts("handle", loop(centre, (rx, ry), 0.0045, t), True),
        ]
        turn = rotation_matrix(side * p["opening"] / 2, Z_AXIS)
        parts += [part.moved(turn) for part in lever]
    return parts


@_category(
    "seen", "top arm", (0.2, 0.2, 0.22), scale=1.35, grasp=GraspStyle.hand(2.2, bleed=1.0),
    length=(0.13, 0.16), width=(0.035, 0.042), base_t=(0.007, 0.009), height=(0.045, 0.055),
)  # fmt: skip
def _stapler(p: Params) -> list[Part]:
    length, width, h, bt = p["length"], p["width"], p["height"], p["base_t"]
    mag_top = bt + 0.45 * (h - bt)
    magazine = box((length - 0.03, 0.6 * width, mag_top - bt + 0.002))
    xb, xf = length / 2 - 0.004, -length / 2 + 0.002
    side = [
        (xb, mag_top),
        (xb, 0.9 * h),
        (xb - 0.025, h),
        (xf + 0.02, 0.86 * h),
        (xf, 0.7 * h),
        (xf, mag_top),
    ]
    arm = hull(np.array([(x, y, z) for x, z in side for y in (-0.42 * width, 0.42 * width)]))
    return [
        Part("base", extrude(rounded_rect(length, width, 0.3 * width), 0.0, bt)),
        Part("magazine", place(magazine, (-0.004, 0.0, (bt + mag_top) / 2))),
        Part("top", arm, True),
        Part(
            "hinge",
            place(cylinder(0.008, 0.8 * width, 12), (xb - 0.01, 0, mag_top), X_AXIS, np.pi / 2),
        ),
    ]


@_category(
    "seen", "handle", (0.86, 0.84, 0.78), scale=1.75, grasp=GraspStyle.hand(2.0),
    radius=(0.065, 0.073), height=(0.072, 0.085), wall=(0.0035, 0.0045), base=(0.005, 0.006),
    spout_len=(0.07, 0.085), handle_reach=(0.035, 0.045), handle_w=(0.014, 0.018),
    handle_t=(0.01, 0.012),
)  # fmt: skip
def _teapot(p: Params) -> list[Part]:
    r, h, s = p["radius"], p["height"], p["spout_len"]
    profile = np.array([[0.7 * r, 0.0], [0.98 * r, 0.25 * h], [0.97 * r, 0.6 * h], [0.62 * r, h]])
    lid = revolve(
        np.array(
            [
                [0.62 * r + 0.003, h],
                [0.6 * r, h + 0.006],
                [0.35 * r, h + 0.018],
                [0.08 * r, h + 0.022],
            ]
        )
    )
    knob = revolve(np.array([[0.006, h + 0.02], [0.011, h + 0.03], [0.006, h + 0.036]]), 16)
    path = np.array(
        [
            [-0.85 * r, 0, 0.3 * h],
            [-r - 0.25 * s, 0, 0.42 * h],
            [-r - 0.6 * s, 0, 0.62 * h],
            [-r - s, 0, 0.85 * h],
        ]
    )
    spout = sweep(path, [ellipse(w, w, 12) for w in (0.034, 0.024, 0.018, 0.014)], up=Y_AXIS)
    return [
        *_vessel(p, profile, count=8),
        Part("lid", lid),
        Part("knob", knob),
        *_side_handle(p, profile, 0.78 * h, 0.3 * h),
        *_parts("spout", spout),
    ]


@_category(
    "seen", "handle", (0.2, 0.55, 0.85), scale=1.35, grasp=GraspStyle.hand(3.0),
    length=(0.175, 0.19), handle_w=(0.025, 0.029), handle_t=(0.011, 0.013),
    head_len=(0.024, 0.028), head_w=(0.01, 0.012), bristle_h=(0.005, 0.007),
    neck_ratio=(0.5, 0.6),
)  # fmt: skip
def _toothbrush(p: Params) -> list[Part]:
    head, neck, t = p["head_len"], p["head_len"] + 0.04, p["handle_t"]
    handle = tool_handle(p["length"] - neck, p["handle_w"], t, segments=3, bulge=0.12, flare=0.0)
    bristles = box((0.9 * head, 0.85 * p["head_w"], p["bristle_h"]))
    return [
        *_parts("handle", _shifted(handle, neck), True),
        *_parts(
            "neck",
            along_x(
                [head - 0.003, neck + 0.003],
                rounded_rect(p["neck_ratio"] * p["handle_w"], 0.55 * t),
            ),
        ),
        Part("head", place(box((head, p["head_w"], 0.55 * t)), (head / 2, 0.0, 0.0))),
        Part("bristles", place(bristles, (head / 2, 0.0, 0.27 * t + p["bristle_h"] / 2))),
    ]


@_category(
    "seen", "tube", (0.92, 0.92, 0.95), scale=1.53, grasp=GraspStyle.hand(2.0),
    length=(0.15, 0.19), diameter=(0.032, 0.04), crimp_w=(0.045, 0.055), cap_r=(0.01, 0.013),
    cap_len=(0.012, 0.018),
)  # fmt: skip
def _toothpaste(p: Params) -> list[Part]:
    length, d, crimp, cap_r = p["length"], p["diameter"], p["crimp_w"], p["cap_r"]
    s = np.array([0.0, 0.4, 0.75, 1.0])  # round at the shoulder, flat at the crimp
    sections = [ellipse(d + (crimp - d) * k**1.5, 0.9 * d * (1 - k**1.3) + 0.003 * k) for k in s]
    return [
        *_parts("cap", along_x([-p["cap_len"], 0.001], regular_polygon(12, cap_r))),
        *_parts(
            "shoulder", along_x([0.0, 0.012], [ellipse(2.1 * cap_r, 2.1 * cap_r), sections[0]])
        ),
        *_parts("tube", along_x(0.012 + s * (length - 0.024), sections), True),
        Part("seal", place(box((0.012, crimp, 0.002)), (length - 0.006, 0.0, 0.0))),
    ]


# ------------------------------------------------------------------- novel (5)
@_category(
    "novel", "handle", (0.6, 0.42, 0.25), scale=1.1, grasp=GraspStyle.hand(1.5),
    handle_len=(0.24, 0.26), handle_w=(0.03, 0.034), handle_t=(0.021, 0.025),
    head_h=(0.09, 0.11), edge_len=(0.07, 0.09), head_t=(0.022, 0.027), curve=(0.004, 0.01),
)  # fmt: skip
def _axe(p: Params) -> list[Part]:
    t, head_h, edge = p["head_t"], p["head_h"], p["edge_len"]
    handle = tool_handle(p["handle_len"], p["handle_w"], p["handle_t"], 5, 0.04, 0.2, p["curve"])
    blade = [  # wedge from the eye to the edge, bearded towards the handle
        box_points((0.034, 0.001, 0.9 * t), (0.0, 0.016, 0.0)),
        box_points((0.55 * edge, 0.001, 0.008), (0.08 * edge, head_h - 0.03, 0.0)),
        box_points((edge, 0.001, 0.0016), (0.15 * edge, head_h - 0.02, 0.0)),
    ]
    return [
        *_parts("handle", _shifted(handle, -0.015), True),
        Part("poll", place(box((0.036, 0.04, t)), (0.0, -0.004, 0.0))),
        Part("blade", hull(np.vstack(blade))),
    ]


@_category(
    "novel", "grip near the tip", (0.95, 0.75, 0.15), scale=1.3, grasp=GraspStyle.hand(1.5),
    length=(0.17, 0.19), across_flats=(0.016, 0.018), tip_len=(0.016, 0.02),
    ferrule_len=(0.008, 0.011), eraser_len=(0.006, 0.009), grip_frac=(0.28, 0.35),
)  # fmt: skip
def _pencil(p: Params) -> list[Part]:
    a, tip, length = p["across_flats"] / 2, p["tip_len"], p["length"]
    hexagon = regular_polygon(6, a)  # lies on a flat
    grip_end = tip + p["grip_frac"] * length
    ferrule = length - p["ferrule_len"] - p["eraser_len"]
    lead = ellipse(0.0024, 0.0024, 6)
    return [
        Part(
            "lead", hull(np.vstack([[0.0, 0.0, 0.0], along_x([0.005, 0.0051], lead)[0].vertices]))
        ),
        *_parts("tip", along_x([0.005, tip], [lead, hexagon])),
        *_parts("grip", along_x([tip, grip_end], hexagon), True),
        *_parts("shaft", along_x([grip_end, ferrule], hexagon)),
        *_parts(
            "ferrule",
            along_x([ferrule - 0.002, ferrule + p["ferrule_len"]], regular_polygon(12, a)),
        ),
        *_parts(
            "eraser", along_x([ferrule + p["ferrule_len"], length], regular_polygon(12, 0.92 * a))
        ),
    ]


@_category(
    "novel", "handles", (0.8, 0.15, 0.12), scale=1.3, grasp=GraspStyle.hand(1.5),
    handle_len=(0.1, 0.12), jaw_len=(0.045, 0.055), spread=(0.3, 0.42), grip_w=(0.018, 0.021),
    grip_t=(0.016, 0.019), jaw_w=(0.016, 0.02), thickness=(0.015, 0.017),
)  # fmt: skip
def _pliers(p: Params) -> list[Part]:
    jaw_len, jaw_w, t = p["jaw_len"], p["jaw_w"], p["thickness"]
    parts = [Part("pivot", cylinder(0.55 * jaw_w, 1.1 * t, 16))]
    for side in (1.0, -1.0):
        heel = box_points((0.0, jaw_w / 2, t), (0.01, side * jaw_w / 4, 0.0))
        nose = box_points((0.0, 0.0025, 0.6 * t), (-jaw_len, side * 0.00125, 0.0))
        grip = tool_handle(p["handle_len"], p["grip_w"], p["grip_t"], 3, 0.1, 0.08, side * 0.005)
        turn = rotation_matrix(side * p["spread"] / 2, Z_AXIS)
        grip = [place(m, (0.008, side * 0.003, 0.0)).apply_transform(turn) for m in grip]
        parts += [Part("jaw", hull(np.vstack([heel, nose]))), *_parts("handle", grip, True)]
    return parts


# A saucepan is a deep, straight-walled pan with a longer handle.
_category(
    "novel", "handle", (0.7, 0.7, 0.72), name="saucepan", scale=1.5, grasp=GraspStyle.hand(2.0),
    radius=(0.07, 0.078), depth=(0.075, 0.09), bottom_ratio=(1.0, 1.0), wall=(0.003, 0.004),
    base=(0.005, 0.006), handle_len=(0.12, 0.14), handle_tilt=(0.05, 0.15),
    handle_w=(0.02, 0.024), handle_t=(0.014, 0.016),
)(_pan)  # fmt: skip


@_category(
    "novel", "shank", (0.62, 0.64, 0.68), scale=1.3, grasp=GraspStyle.hand(1.5),
    length=(0.15, 0.19), shank_w=(0.02, 0.024), shank_t=(0.016, 0.018), size=(0.01, 0.014),
)  # fmt: skip
def _wrench(p: Params) -> list[Part]:
    length, w, size = p["length"], p["shank_w"], p["size"]
    t = p["shank_t"] + 0.002  # the heads are thicker than the shank
    shank = along_x(
        [0.0, 0.5 * length, length], [rounded_rect(k * w, p["shank_t"]) for k in (1.1, 1.0, 0.85)]
    )
    prong = 0.6 * size
    jaw = [place(box((0.012, size + 2 * prong, t)), (0.002, 0.0, 0.0))]
    for side in (1.0, -1.0):  # the open end's two prongs around a size-wide slot
        y0, y1 = side * size / 2, side * (size / 2 + prong)
        outline = np.array(
            [[-0.004, y0], [-0.004, y1], [-1.2 * size, 0.7 * y1 + 0.3 * y0], [-1.2 * size, y0]]
        )
        jaw.append(extrude(outline, -t / 2, t / 2))
    turn = rotation_matrix(np.radians(15), Z_AXIS)
    ring_r = 0.58 * size + 0.003
    return [
        *_parts("jaw", [m.apply_transform(turn) for m in jaw]),
        *_parts("shank", shank, True),
        *_parts("box_end", loop((length + ring_r, 0.0, 0.0), (ring_r, ring_r), 0.006, t)),
    ]


def builtin_names() -> list[str]:
    """Names of the built-in categories: the 16 seen, then the 5 novel, each alphabetical."""
    return list(CATEGORIES)


class UnknownCategoryError(KeyError, ValueError):
    """No built-in category has this name (a KeyError and a ValueError)."""

    def __str__(self) -> str:
        return str(self.args[0])


def make_builtin(category: str, seed: int = 0, n_participants: int = 50) -> ObjectAsset:
    """Generate one instance of a built-in category.

    The seed draws the proportions and the simulated participants' grasps; the asset is
    turned so its affordance region faces +x, with the yaw range that turns it to the hand
    (:func:`~graff.objects.parts.turn_to_front`); it is
    named ``category`` for seed 0 and ``f"{category}-{seed}"`` otherwise. Its metadata
    records the seed, the drawn parameters, the colour and the functional parts. Raises
    :class:`UnknownCategoryError` (a KeyError and a ValueError) for an unknown category.
    """
    spec = CATEGORIES.get(category)
    if spec is None:
        raise UnknownCategoryError(
            f"unknown built-in category {category!r}; choose from: {', '.join(CATEGORIES)}"
        )
    rng = np.random.default_rng(seed)
    params = spec.sample(rng)
    parts = spec.design(params)
    metadata = {
        "seed": seed,
        "params": dict(params),
        "rgba": list(spec.rgba),
        "functional": spec.functional,
        "functional_parts": sorted({part.name for part in parts if part.functional}),
        "contact_participants": n_participants,
    }
    asset = assemble(
        name=category if seed == 0 else f"{category}-{seed}",
        category=category,
        split=spec.split,
        parts=parts,
        contact=make_contact_fn(rng, n_participants, spec.grasp),
        metadata=metadata,
    )
    return turn_to_front(asset)
