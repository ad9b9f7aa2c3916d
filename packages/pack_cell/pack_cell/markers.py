"""The box as the cell knows it, as a visualization_msgs/MarkerArray for RViz and Foxglove.

Pure functions, no DDS: ``cell_markers`` draws a box, a list of items (``ItemMark``) and the current
item's candidates (``CandidateMark``); ``record_items`` and ``candidate_marks`` build those lists
from what a real cell has: its own record of the box (``BoxRecord``: what its reset put in, what it
released where), the poses its twin located (``BoxTwin.located``, where a twin of this record was
built) and the catalogue. Never the simulator's state (``SceneState``, a
placement result's rest pose): a real cell has no such thing. The packer node publishes
``box_view`` on ``pack/packer/markers`` after each reset, before each drop and after each
placement (docs/cell.md, "Watching the cell in RViz or Foxglove").

Every array starts with a DELETEALL and then adds everything it shows, so each one replaces the
last whatever came before it (a packer that restarted does not know what it published), nothing
accumulates, and a viewer that opens late gets the whole picture from the latched last array.
Namespaces and ids are stable:

========== ====================================================================================
ns         markers
========== ====================================================================================
box        0 the floor, 1-4 the walls (+x, -x, +y, -y): cardboard, translucent
items      one per item of the record, id = its place in it (the reset's items first, then the
           releases): the catalogue mesh (file:// URI of the asset cache's OBJ, in the item's
           frame) where it is on disk, else a CUBE / CYLINDER / SPHERE of its size; coloured by
           class (``CLASS_COLOURS``). A reset item no twin located (its pose unknown) is a line of
           text beside the box instead
labels     the item's name above it, same id
candidates the current item's candidates, id = rank: ARROWs along the placement's yaw, coloured
           by score (``score_colour``: dark violet 0 to yellow 1), grey where no score is known
verdicts   a sphere at a candidate the twin checked, same id: green accepted, red refused
executed   0 the placement executed (or being executed): a larger white arrow; 1 its text
========== ====================================================================================
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pack_cell.box_record import BoxRecord
from pack_msgs_py.box import BoxSpec
from pack_msgs_py.names import BOX_FRAME
from pack_msgs_py.payloads import PlacementCandidate
from pack_msgs_py.poses import yaw_to_quaternion

if TYPE_CHECKING:
    from visualization_msgs.msg import Marker, MarkerArray

    from pack_cell.placement_loop import Verification
    from pack_cell.twin import BoxTwin
    from pack_sim.assets.item_library import ItemLibrary

RGBA = tuple[float, float, float, float]

# --- the palette, written once ---------------------------------------------------------------------

CLASS_COLOURS: dict[tuple[bool, bool], RGBA] = {
    (True, True): (0.20, 0.45, 0.90, 0.9),  # hard stackable: blue
    (True, False): (0.15, 0.75, 0.85, 0.9),  # hard nonstackable: cyan
    (False, True): (0.95, 0.70, 0.15, 0.9),  # soft stackable: amber
    (False, False): (0.85, 0.35, 0.75, 0.9),  # soft nonstackable: magenta
}
"""An item's colour by its class, (hard, stackable)."""
ACCEPTED: RGBA = (0.10, 0.90, 0.20, 1.0)
REFUSED: RGBA = (0.95, 0.10, 0.10, 1.0)
EXECUTED: RGBA = (1.0, 1.0, 1.0, 1.0)
NO_SCORE: RGBA = (0.6, 0.6, 0.6, 1.0)
LABEL: RGBA = (1.0, 1.0, 1.0, 1.0)
WALL_ALPHA, FLOOR_ALPHA = 0.25, 0.5
SCORE_STOPS = (  # viridis at 0, 0.25, 0.5, 0.75, 1
    (0.267, 0.005, 0.329),
    (0.229, 0.322, 0.546),
    (0.128, 0.567, 0.551),
    (0.369, 0.789, 0.383),
    (0.993, 0.906, 0.144),
)

# --- sizes (m) ------------------------------------------------------------------------------------

TEXT_HEIGHT = 0.018
ARROW = (0.045, 0.006, 0.006)  # length, width, height
EXECUTED_ARROW = (0.07, 0.012, 0.012)
VERDICT_DIAMETER = 0.012
LIFT = 0.01  # arrows and spheres float this far above the surface they point at

NAMESPACES = ("box", "items", "labels", "candidates", "verdicts", "executed")
SHAPES = {  # the catalogue's shapes as marker shapes (a mesh item without its file: a box)
    "box": "CUBE",
    "bag": "CUBE",
    "mesh": "CUBE",
    "cylinder": "CYLINDER",
    "bottle": "CYLINDER",
    "sphere": "SPHERE",
    "ellipsoid": "SPHERE",
    "pear": "SPHERE",
    "strawberry": "SPHERE",
    "banana": "SPHERE",
}


@dataclass(frozen=True)
class ItemMark:
    """One item in the box as the cell knows it."""

    index: int  # its place in the cell's record: the marker id
    name: str
    hard: bool
    stackable: bool
    shape: str  # the catalogue's shape
    size: tuple[float, float, float]  # x, y, z extents in its resting pose (m)
    pose: tuple[float, float, float, float] | None  # bottom centre x, y, z and yaw; None: not located
    mesh: str = ""  # file:// URI of its mesh (actor frame); "" = a shape of its size
    how: str = ""  # where the pose comes from: "release" (its release command) or the twin's ``how``


@dataclass(frozen=True)
class CandidateMark:
    """One candidate place of the current item."""

    x: float
    y: float
    z: float  # the surface it points at
    yaw: float
    score: float | None = None  # the network's, 0..1; None: unknown (a place of the twin's own)
    verdict: bool | None = None  # the twin's: True accepted, False refused, None not checked
    clause: str = ""
    executed: bool = False


def score_colour(score: float | None) -> RGBA:
    """A score in [0, 1] (clipped) as viridis, dark violet to yellow; grey for None or NaN."""
    if score is None or not math.isfinite(score):
        return NO_SCORE
    t = min(max(float(score), 0.0), 1.0) * (len(SCORE_STOPS) - 1)
    k = min(int(t), len(SCORE_STOPS) - 2)
    f = t - k
    lo, hi = SCORE_STOPS[k], SCORE_STOPS[k + 1]
    r, g, b = (a + (c - a) * f for a, c in zip(lo, hi))
    return (r, g, b, 1.0)


# --- the array --------------------------------------------------------------------------------------


def cell_markers(
    box: BoxSpec,
    items: Sequence[ItemMark] = (),
    candidates: Sequence[CandidateMark] = (),
    *,
    stamp: Any = None,
    frame_id: str = BOX_FRAME,
) -> MarkerArray:
    """DELETEALL, then the box, the items and their labels, the candidates (by rank) and the one
    executed (the module docstring). ``stamp``: a builtin_interfaces/Time (default zero)."""
    from builtin_interfaces.msg import Time
    from visualization_msgs.msg import Marker, MarkerArray

    stamp = stamp if stamp is not None else Time()

    def marker(ns: str, mid: int, kind: int, **fields: Any) -> Marker:
        m = Marker(ns=ns, id=int(mid), type=kind, action=Marker.ADD, **fields)
        m.header.frame_id, m.header.stamp = frame_id, stamp
        return m

    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id, clear.header.stamp = frame_id, stamp
    out = [clear, *_box(box, marker, Marker)]
    beside = 0  # reset items whose pose is unknown: a column of text beside the box
    for item in items:
        colour = CLASS_COLOURS[(item.hard, item.stackable)]
        if item.pose is None:
            position = (box.half_x + box.wall + 0.12, box.half_y - 0.03 * beside, 0.0)
            beside += 1
            out.append(
                marker(
                    "items",
                    item.index,
                    Marker.TEXT_VIEW_FACING,
                    pose=_pose(position),
                    scale=_vector(0.0, 0.0, TEXT_HEIGHT),
                    color=_colour(colour),
                    text=f"{item.name} (in the box, not located)",
                )
            )
            continue
        x, y, z, yaw = item.pose
        sx, sy, sz = item.size
        if item.mesh:
            out.append(
                marker(
                    "items",
                    item.index,
                    Marker.MESH_RESOURCE,
                    pose=_pose((x, y, z), yaw),
                    scale=_vector(1.0, 1.0, 1.0),
                    color=_colour(colour),
                    mesh_resource=item.mesh,
                    mesh_use_embedded_materials=False,  # the class colour, not the print
                )
            )
        else:
            out.append(
                marker(
                    "items",
                    item.index,
                    getattr(Marker, SHAPES.get(item.shape, "CUBE")),
                    pose=_pose((x, y, z + sz / 2), yaw),
                    scale=_vector(sx, sy, sz),
                    color=_colour(colour),
                )
            )
        out.append(
            marker(
                "labels",
                item.index,
                Marker.TEXT_VIEW_FACING,
                pose=_pose((x, y, z + sz + 0.02)),
                scale=_vector(0.0, 0.0, TEXT_HEIGHT),
                color=_colour(LABEL),
                text=item.name,
            )
        )
    executed = None
    for rank, c in enumerate(candidates):
        out.append(
            marker(
                "candidates",
                rank,
                Marker.ARROW,
                pose=_arrow_pose(c, ARROW[0]),
                scale=_vector(*ARROW),
                color=_colour(score_colour(c.score)),
            )
        )
        if c.verdict is not None:
            out.append(
                marker(
                    "verdicts",
                    rank,
                    Marker.SPHERE,
                    pose=_pose((c.x, c.y, c.z + LIFT)),
                    scale=_vector(VERDICT_DIAMETER, VERDICT_DIAMETER, VERDICT_DIAMETER),
                    color=_colour(ACCEPTED if c.verdict else REFUSED),
                )
            )
        if c.executed and executed is None:
            executed = c
    if executed is not None:
        out.append(
            marker(
                "executed",
                0,
                Marker.ARROW,
                pose=_arrow_pose(executed, EXECUTED_ARROW[0], lift=2 * LIFT),
                scale=_vector(*EXECUTED_ARROW),
                color=_colour(EXECUTED),
            )
        )
        out.append(
            marker(
                "executed",
                1,
                Marker.TEXT_VIEW_FACING,
                pose=_pose((executed.x, executed.y, executed.z + 0.06)),
                scale=_vector(0.0, 0.0, TEXT_HEIGHT),
                color=_colour(EXECUTED),
                text=executed_text(executed),
            )
        )
    return MarkerArray(markers=out)


def executed_text(c: CandidateMark) -> str:
    """What the executed placement's text says: where, its score, the twin's verdict."""
    parts = [f"({c.x:+.3f}, {c.y:+.3f}) yaw {math.degrees(c.yaw):.0f} deg"]
    if c.score is not None and math.isfinite(c.score):
        parts.append(f"score {c.score:.2f}")
    if c.verdict is not None:
        parts.append(
            f"twin: {'accepted' if c.verdict else 'refused'}" + (f" ({c.clause})" if c.clause else "")
        )
    return ", ".join(parts)


def _box(box: BoxSpec, marker: Any, Marker: Any) -> list[Marker]:
    """The floor and the four walls as cubes, as the simulator builds them (pack_sim.world)."""
    hx, hy, w, f = box.half_x, box.half_y, box.wall, box.floor
    wall_h, wall_zc = box.inner_z + f, box.inner_z / 2 - f / 2
    parts = [  # centre, full size
        ((0.0, 0.0, -f / 2), (2 * (hx + w), 2 * (hy + w), f)),
        ((hx + w / 2, 0.0, wall_zc), (w, 2 * (hy + w), wall_h)),
        ((-hx - w / 2, 0.0, wall_zc), (w, 2 * (hy + w), wall_h)),
        ((0.0, hy + w / 2, wall_zc), (2 * hx, w, wall_h)),
        ((0.0, -hy - w / 2, wall_zc), (2 * hx, w, wall_h)),
    ]
    r, g, b = box.color
    return [
        marker(
            "box",
            k,
            Marker.CUBE,
            pose=_pose(centre),
            scale=_vector(*size),
            color=_colour((r, g, b, FLOOR_ALPHA if k == 0 else WALL_ALPHA)),
        )
        for k, (centre, size) in enumerate(parts)
    ]


def _arrow_pose(c: CandidateMark, length: float, lift: float = LIFT) -> Any:
    """An arrow along the placement's yaw, centred over the place (an ARROW starts at its pose)."""
    return _pose((c.x - length / 2 * math.cos(c.yaw), c.y - length / 2 * math.sin(c.yaw), c.z + lift), c.yaw)


def _pose(position: Sequence[float], yaw: float = 0.0) -> Any:
    from geometry_msgs.msg import Point, Pose, Quaternion

    x, y, z, w = yaw_to_quaternion(yaw)
    return Pose(
        position=Point(x=float(position[0]), y=float(position[1]), z=float(position[2])),
        orientation=Quaternion(x=x, y=y, z=z, w=w),
    )


def _vector(x: float, y: float, z: float) -> Any:
    from geometry_msgs.msg import Vector3

    return Vector3(x=float(x), y=float(y), z=float(z))


def _colour(rgba: Sequence[float]) -> Any:
    from std_msgs.msg import ColorRGBA

    r, g, b, a = (float(v) for v in rgba)
    return ColorRGBA(r=r, g=g, b=b, a=a)


# --- what the cell knows of its box -----------------------------------------------------------------


def record_items(
    record: BoxRecord,
    library: ItemLibrary,
    box: BoxSpec,
    twin: BoxTwin | None = None,
) -> list[ItemMark]:
    """The record's items (the reset's first, then the releases), each where the cell knows it:
    where ``twin`` located it, if the twin is of this record (an item it holds under another name
    is not used); a release the twin has not located (the last one: the twin was built before its
    drop) at its release pose, resting on the items drawn before it under its centre (the floor
    where there is none); a reset item no twin located has no pose."""
    located: dict[str, Any] = {}
    entries: list[tuple[str, str, Any]] = []  # (the twin's instance name, item name, release or None)
    if twin is not None:
        from pack_cell.twin import release_instance, reset_instance

        located = {loc.instance: loc for loc in twin.located}
        entries = [(reset_instance(n, k), n, None) for k, n in enumerate(record.reset_items)]
        entries += [(release_instance(r.name, k), r.name, r) for k, r in enumerate(record.releases)]
    else:
        entries = [("", n, None) for n in record.reset_items] + [("", r.name, r) for r in record.releases]
    out: list[ItemMark] = []
    for index, (instance, name, release) in enumerate(entries):
        spec = library.spec(name)
        loc = located.get(instance)
        if loc is not None and loc.name == name:
            p = loc.pose
            pose: tuple[float, float, float, float] | None = (p.x, p.y, max(p.z, 0.0), p.yaw)
            how = loc.how
        elif release is not None:
            x, y = box.clip_xy(release.x, release.y)
            pose, how = (x, y, stack_height(out, x, y), release.yaw), "release"
        else:
            pose, how = None, ""
        out.append(
            ItemMark(
                index=index,
                name=name,
                hard=spec.hard,
                stackable=spec.stackable,
                shape=spec.shape,
                size=(float(spec.size[0]), float(spec.size[1]), float(spec.size[2])),
                pose=pose,
                mesh=mesh_uri(library, name),
                how=how,
            )
        )
    return out


def stack_height(below: Sequence[ItemMark], x: float, y: float) -> float:
    """The top of the highest item of ``below`` whose footprint holds (x, y); 0 (the floor) if none."""
    top = 0.0
    for item in below:
        if item.pose is None:
            continue
        ix, iy, iz, yaw = item.pose
        c, s = math.cos(yaw), math.sin(yaw)
        u, v = c * (x - ix) + s * (y - iy), -s * (x - ix) + c * (y - iy)
        if abs(u) <= item.size[0] / 2 and abs(v) <= item.size[1] / 2:
            top = max(top, iz + item.size[2])
    return top


def mesh_uri(library: ItemLibrary, name: str) -> str:
    """file:// URI of the item's mesh in the asset cache, if it is on disk ("" if not)."""
    path = library.visual_file(name)
    return Path(path).resolve().as_uri() if path is not None and Path(path).is_file() else ""


def candidate_marks(
    candidates: Sequence[PlacementCandidate],
    verification: Verification | None = None,
    executed: tuple[float, float, float] | None = None,
    twin: BoxTwin | None = None,
    tolerance: float = 1e-4,
) -> list[CandidateMark]:
    """The network's candidates (best first), with the twin's verdict where it checked one; then
    the candidates it checked that are not among them (its own places, the heatmap's other best),
    at the surface of ``twin`` there (0 without one); ``executed`` (x, y, yaw): the placement
    executed, flagged (added if it is none of them: clipped into the walls)."""
    checked = list(verification.verdicts) if verification is not None else []
    chosen = verification.chosen if verification is not None else None

    def same(ax: float, ay: float, ayaw: float, bx: float, by: float, byaw: float) -> bool:
        return abs(ax - bx) <= tolerance and abs(ay - by) <= tolerance and abs(ayaw - byaw) <= 1e-3

    def surface(x: float, y: float) -> float:
        return max(float(twin.world.surface_height(x, y)[0]), 0.0) if twin is not None else 0.0

    def score_of(x: float, y: float, yaw: float) -> float | None:
        if chosen is not None and same(x, y, yaw, chosen.x, chosen.y, chosen.yaw):
            return float(chosen.score)
        return None

    out: list[CandidateMark] = []
    for c in candidates:
        verdict = next((v for v in checked if same(c.x, c.y, c.yaw, v[0], v[1], v[2])), None)
        if verdict is not None:
            checked.remove(verdict)
        out.append(
            CandidateMark(
                c.x,
                c.y,
                c.z,
                c.yaw,
                float(c.score),
                None if verdict is None else bool(verdict[3]),
                "" if verdict is None else str(verdict[4]),
            )
        )
    for x, y, yaw, accepted, clause in checked:
        out.append(CandidateMark(x, y, surface(x, y), yaw, score_of(x, y, yaw), bool(accepted), str(clause)))
    if executed is not None:
        ex, ey, eyaw = executed
        k = next((i for i, c in enumerate(out) if same(c.x, c.y, c.yaw, ex, ey, eyaw)), None)
        if k is None:
            out.append(CandidateMark(ex, ey, surface(ex, ey), eyaw, score_of(ex, ey, eyaw), executed=True))
        else:
            c = out[k]
            out[k] = CandidateMark(c.x, c.y, c.z, c.yaw, c.score, c.verdict, c.clause, executed=True)
    return out


def box_view(
    box: BoxSpec,
    record: BoxRecord,
    library: ItemLibrary,
    *,
    twin: BoxTwin | None = None,
    candidates: Sequence[PlacementCandidate] = (),
    verification: Verification | None = None,
    executed: tuple[float, float, float] | None = None,
    stamp: Any = None,
) -> MarkerArray:
    """The packer's whole picture in one call: ``record_items`` and ``candidate_marks`` drawn by
    ``cell_markers``."""
    items = record_items(record, library, box, twin)
    marks = candidate_marks(candidates, verification, executed, twin) if candidates or executed else []
    return cell_markers(box, items, marks, stamp=stamp)
