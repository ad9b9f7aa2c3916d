"""Locating known items in the scene cloud: a 4-DOF ICP (x, y, z, yaw) of an item's model cloud.

The physics twin of the box is built from what a real cell has: the scene cloud of the camera above
the box (box frame, a partial view from above), the record of the items the cell released (name and
release pose) and the names of the items a reset put in (poses unknown). It must find where each
item really came to rest. Items rest on a face in their canonical orientation (the catalogue's
resting pose), so the pose to find has four degrees of freedom: x, y, the height z of the item's
bottom centre, and the yaw about z.

Why not a library ICP: a full 6-DOF ICP of a complete model against a top-only partial view tends
to tilt the model (nothing in the view pins the hidden sides and bottom, so rolling the model to
lay more of its surface onto the seen points lowers the error), and Open3D's ICP has no DOF
constraint. So this module does its own constrained ICP: only the model points a camera straight
above would see are matched, roll and pitch stay zero, z comes from the pairs' mean z offset, and
the bottom may not sink below the floor (``MIN_Z``: a box sunk to the depth of its own height
would lay its top on the floor, a perfect fit).

xy and yaw are not a Procrustes (Kabsch) of nearest-neighbour pairs either: on a flat top each
inner model point pairs with the scene point right beside it, only the thin strip along an edge
pulls, and such an ICP crawls (a cracker box started 15 mm and 17 degrees off was still 9 mm and
10 degrees off after 40 iterations). ``register_item`` instead gives the footprints of the
matched model surface and of the matched scene surface the same xy centroid and axes, which closes
an offset within the pair distance in one step, and scans the yaw once on a height map. See
``register_item``.

``search_item`` finds an item whose pose is unknown: starts at the centroids of the patches of
points above the floor and on a grid over them, times yaws over [0, pi) (boxes, cans and fruit
look the same from above after a half turn), each scored on a height map of the scene, then
``register_item`` from the best few. ``explained`` tells which scene points the located items
account for, so that the twin sees what its record misses.

Model clouds are those of ``pack_sim.assets.item_cloud``: the item in its canonical resting pose,
its bottom centre at the origin. Everything here is numpy and scipy, and deterministic. On one
2.6 GHz core, with 4,000-point models and a 10,000-point scene: ``register_item`` 10-45 ms (a
cracker box the slowest), ``search_item`` 30-140 ms per item; sub-millimetre on synthetic scenes,
about 1-2 mm on rendered ones (tests/test_perception_item_registration.py has the figures).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

__all__ = [
    "MIN_Z",
    "ItemPose",
    "Registration",
    "explained",
    "place",
    "register_item",
    "search_item",
    "seen_through",
    "visibility_cell",
    "visible_from_above",
]

MIN_Z = -0.005
"""Lowest bottom height (m) a registration may give: an item rests on the floor or on something."""
ABOVE_FLOOR = 0.01
"""Scene points higher than this (m) belong to items, not to the floor (where searches start)."""
MIN_PAIRS = 6
"""Fewer matched points than this cannot fix a pose: the ICP stops."""
NEIGHBOURS = 8
"""Scene neighbours queried per model point: the nearest makes the pair, all those within the pair
distance make the matched scene surface (a scene point near the model is among the nearest few of
some model point)."""
FOOTPRINT_CELL = 0.002
"""Cell (m) of the footprints whose moments the ICP matches (twice this while the distance shrinks)."""
ANISOTROPY = 0.08
"""Below this a footprint is too round for its principal axis to give the yaw (a can, a square)."""
SQUARENESS = 0.2
"""Below this a footprint has no four-fold axis to give the yaw (a can; a box twice as long as
wide, where the four-fold harmonic turns from the diagonals to the long axis)."""
WIDE_ITERATIONS = 4
"""Iterations over which the pair distance shrinks to its tight value."""
SCAN_SPAN = math.radians(25)
"""How far (rad) either way ``register_item`` scans the yaw once the pair distance is tight."""
SCAN_STEP = math.radians(1)
SEARCH_CELL = 0.005
"""Cell (m) of the height map ``search_item`` scores its starts on (about a scene point spacing)."""


@dataclass(frozen=True)
class ItemPose:
    """A resting item's pose in the box frame: bottom centre (x, y, z) (m) and yaw about z (rad)."""

    x: float
    y: float
    z: float
    yaw: float

    def matrix(self) -> np.ndarray:
        """The 4x4 transform from the model frame (canonical pose, bottom centre at the origin)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array(
            [[c, -s, 0.0, self.x], [s, c, 0.0, self.y], [0.0, 0.0, 1.0, self.z], [0.0, 0.0, 0.0, 1.0]]
        )


@dataclass(frozen=True)
class Registration:
    """Where an item was found and how well its visible surface fits the scene there.

    ``fitness``: share of the visible placed model points with a scene point within the call's
    ``max_distance``; ``rmse`` (m): their distances' root mean square (inf when none);
    ``iterations``: ICP updates made."""

    pose: ItemPose
    fitness: float
    rmse: float
    iterations: int


def place(model_xyz: np.ndarray, pose: ItemPose) -> np.ndarray:
    """The model cloud (canonical pose, bottom centre at the origin) moved to ``pose``: (n, 3) float64."""
    xyz = np.asarray(model_xyz, dtype=np.float64).reshape(-1, 3)
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    out = np.empty_like(xyz)
    out[:, 0] = c * xyz[:, 0] - s * xyz[:, 1] + pose.x
    out[:, 1] = s * xyz[:, 0] + c * xyz[:, 1] + pose.y
    out[:, 2] = xyz[:, 2] + pose.z
    return out


def visible_from_above(
    model_xyz: np.ndarray, cell: float = 0.005, depth: float = 0.004, gap: float = 0.015
) -> np.ndarray:
    """Mask of the points a camera straight above would see: per xy grid cell, those within ``depth``
    of the cell's highest point. A top-down view sees tops, not the sides or bottom a model has.

    Also hidden: points more than ``gap`` below the highest point of the 3 x 3 cells around, and
    the cells of the outline lower than a neighbour by more than ``depth``. A cell of a sampled
    model may hold no point of the top (a hole in the sampling, or a sliver of the outline with
    only side points); its highest point is then one of the bottom or low on a side, which would
    pair with the floor. A sloping top (fruit) rises less than ``gap`` across a cell; it loses its
    outermost ring of cells.
    Pick ``cell`` so that a cell of the top holds a point or two (``visibility_cell``).
    Orthographic, so the same at every yaw up to the grid's aliasing: apply it to the placed model.
    The camera 0.75 m above the box also sees a little of the sides near the walls: the scene then
    has points the visible model lacks, which does no harm."""
    xyz = np.asarray(model_xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) == 0:
        return np.zeros(0, dtype=bool)
    ij = np.floor(xyz[:, :2] / cell).astype(np.int64)
    ij -= ij.min(axis=0)
    top = np.full(tuple(ij.max(axis=0) + 1), -np.inf)
    np.maximum.at(top, (ij[:, 0], ij[:, 1]), xyz[:, 2])
    around = ndimage.maximum_filter(top, size=3, mode="constant", cval=-np.inf)
    # An outline cell below its neighbours is a sliver of a side (or a fruit's last rim): hidden.
    outline = ndimage.minimum_filter(top, size=3, mode="constant", cval=-np.inf) == -np.inf
    sliver = outline & (top < around - depth)
    i, j, z = ij[:, 0], ij[:, 1], xyz[:, 2]
    return (z >= top[i, j] - depth) & (z >= around[i, j] - gap) & ~sliver[i, j]


def visibility_cell(model_xyz: np.ndarray) -> float:
    """A ``visible_from_above`` cell for a model cloud: at least 5 mm, and 1.25 point spacings, so
    that a cell of the top holds a point or two and no 3 x 3 block of cells misses the top."""
    return max(0.005, 1.25 * _model_spacing(model_xyz))


def _model_spacing(model_xyz: np.ndarray) -> float:
    """Typical distance between a model cloud's points: sqrt(surface / points), the surface that of
    its bounding box (a sphere's is 1.9 times its own: a coarser cell, the safe side)."""
    xyz = np.asarray(model_xyz, dtype=np.float64).reshape(-1, 3)
    if len(xyz) < 2:
        return 0.0
    a, b, c = xyz.max(axis=0) - xyz.min(axis=0)
    return math.sqrt(2 * (a * b + b * c + c * a) / len(xyz))


def _spacing(scene: np.ndarray, tree: cKDTree) -> float:
    """Median nearest-neighbour distance of the scene's points (a deterministic sample of them)."""
    sample = scene[:: max(1, len(scene) // 256)]
    dist, _ = tree.query(sample, k=2)
    return float(np.median(dist[:, 1]))


@dataclass(frozen=True)
class _Moments:
    centre: np.ndarray  # (2,) xy centroid
    axis: float  # principal axis angle (mod pi)
    anisotropy: float  # 0: round, 1: a line
    square_axis: float  # four-fold symmetry axis angle (mod pi / 2)
    squareness: float  # 0: a disc, about 0.4: a square


def _footprint_moments(xy: np.ndarray, cell: float, radius: float) -> _Moments:
    """The moments of a point set's footprint: the union of discs of ``radius`` around its points,
    rasterised on the grid of ``cell`` squares anchored at the frame's origin.

    Not the points' own moments: a random sample's scatter (a 2,000-point top's centroid by about
    a millimetre and its axis by a degree or two, its holes unevenly spread); its footprint's
    hardly, and one radius grows two footprints alike. A grid fixed in the set's frame changes
    only with the set, so that the ICP comes to rest."""
    ij = np.floor(xy / cell).astype(np.int64)
    r = max(int(math.ceil(radius / cell)), 1)
    lo = ij.min(axis=0) - r
    ij -= lo
    grid = np.zeros(tuple(ij.max(axis=0) + r + 1), dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    u, v = np.mgrid[-r : r + 1, -r : r + 1]
    grid = ndimage.binary_dilation(grid, structure=u**2 + v**2 <= (radius / cell) ** 2)
    cells = (np.column_stack(np.nonzero(grid)) + lo + 0.5) * cell
    centre = cells.mean(axis=0)
    w = (cells[:, 0] - centre[0]) + 1j * (cells[:, 1] - centre[1])
    r2 = (w * w.conj()).real
    second, fourth = (w**2).mean() / max(r2.mean(), 1e-30), (w**4).mean() / max((r2**2).mean(), 1e-30)
    return _Moments(centre, 0.5 * np.angle(second), abs(second), 0.25 * np.angle(fourth), abs(fourth))


def _turned(m: _Moments, yaw: float) -> _Moments:
    """Moments taken in a model frame, turned by its yaw (the centre stays in the model frame)."""
    return _Moments(m.centre, m.axis + yaw, m.anisotropy, m.square_axis + yaw, m.squareness)


def _round(m: _Moments) -> bool:
    """A footprint with neither a principal axis nor a four-fold one (a can, a fruit)."""
    return m.anisotropy < ANISOTROPY and m.squareness < SQUARENESS


def _folded(d: float, period: float) -> float:
    """An angle difference folded into [-period / 2, period / 2)."""
    return float((d + period / 2) % period - period / 2)


def _turn(model: _Moments, scene: _Moments, whole: _Moments | None = None) -> float:
    """The yaw that turns the model footprint's axes onto the scene footprint's (both in the box
    frame): by the four-fold axis (mod pi / 2) where both footprints have one, by the principal
    axis (mod pi) for an elongated item, none for a disc. For a box the four-fold axis is the
    sharper: where a principal axis only just stands out (a 85 x 73 mm gelatin box, 420 scene
    points) it scatters by degrees, the four-fold by a fraction of one.

    ``whole``: the moments of the model's whole visible footprint; given, the principal axes of it
    and of the scene choose among turn + k pi / 2 (a near-square seen through a window one side
    short, a quarter turn off, has lost its principal axis and fits well)."""
    if min(model.squareness, scene.squareness) >= SQUARENESS:
        turn = _folded(scene.square_axis - model.square_axis, math.pi / 2)
        if whole is not None and min(whole.anisotropy, scene.anisotropy) >= ANISOTROPY:
            turn += math.pi / 2 * round(_folded(scene.axis - whole.axis - turn, math.pi) / (math.pi / 2))
        return turn
    if min(model.anisotropy, scene.anisotropy) >= ANISOTROPY:
        return _folded(scene.axis - model.axis, math.pi)
    return 0.0


def _wrap(yaw: float) -> float:
    """Yaw in [-pi, pi)."""
    return float((yaw + math.pi) % (2 * math.pi) - math.pi)


def register_item(
    model_xyz: np.ndarray,
    scene_xyz: np.ndarray,
    initial: ItemPose,
    *,
    max_distance: float = 0.02,
    iterations: int = 40,
    tolerance: float = 1e-5,
    scene_tree: cKDTree | None = None,
    min_z: float = MIN_Z,
) -> Registration:
    """A 4-DOF ICP of the model's visible surface onto the scene, from ``initial``.

    Each iteration places the model's points seen from above and pairs them with scene points
    within the pair distance: the model points with a scene point near make the matched model
    surface, the scene points near them the matched scene surface. z moves by the pairs' mean z
    offset (to the near scene point most nearly straight below or above each model point: on a
    fruit's slope the nearest lies aside). xy and yaw move, in closed form, so that the footprints
    of the two matched surfaces (``_footprint_moments``) get the same centroid and axes: an offset
    within the pair distance closes in one step. (A Procrustes of the nearest-neighbour pairs, the
    textbook step, crawls on a flat top: see the module docstring.)

    The pair distance shrinks from ``max_distance`` to a quarter of it (but at least three scene
    point spacings) over the first ``WIDE_ITERATIONS``: wide to pull in a guess a couple of
    centimetres off, then tight, so that a neighbour a few millimetres away stops pulling. While
    it is wide only xy and z move, and the matched scene surface is the pairs' scene points alone
    (a wide window takes in neighbours and stops at walls, and its axes would turn the model the
    wrong way); then the yaw is scanned once (``_scan_yaw``), and from there on the axes turn the
    model too (a round footprint keeps its yaw). It stops when an update moves no model point more
    than ``tolerance`` (m), or when the matched sets come back (points crossing the pair distance
    to and fro: the cycle's poses are averaged). z is held at or above ``min_z``.
    ``scene_tree``: a cKDTree of ``scene_xyz``, to share between calls.

    What the camera sees of the model is taken once, at ``initial``: from straight above it is the
    same at every yaw (up to the grid's aliasing), and a fixed set lets the ICP come to rest."""
    model = np.asarray(model_xyz, dtype=np.float64).reshape(-1, 3)
    scene = np.asarray(scene_xyz, dtype=np.float64).reshape(-1, 3)
    if len(scene) < MIN_PAIRS or len(model) == 0:
        return Registration(initial, 0.0, math.inf, 0)
    tree = scene_tree if scene_tree is not None else cKDTree(scene)
    seen = model[visible_from_above(place(model, initial), visibility_cell(model))]
    scene_spacing = _spacing(scene, tree)
    footprint_radius = 2.5 * max(0.5 * _model_spacing(model), scene_spacing)
    whole = _footprint_moments(seen[:, :2], FOOTPRINT_CELL, footprint_radius)
    reach = max(float(np.sqrt((seen[:, :2] ** 2).sum(axis=1).max())), 1e-3)
    tight = min(max_distance, max(max_distance / 4, 3 * scene_spacing))
    shrink = WIDE_ITERATIONS
    padded = np.concatenate([scene, np.full((1, 3), np.inf)])
    x, y, z, yaw = float(initial.x), float(initial.y), float(max(initial.z, min_z)), float(initial.yaw)
    history: list[tuple[float, float, float, float]] = []  # the pose after each update
    met: dict[bytes, int] = {}
    done = 0
    for k in range(iterations):
        distance = max_distance + (tight - max_distance) * min(k / shrink, 1.0)
        if k == shrink and not _round(whole):
            yaw = _scan_yaw(seen, scene, ItemPose(x, y, z, yaw), tight)
        visible = place(seen, ItemPose(x, y, z, yaw))
        dist, idx = tree.query(visible, k=NEIGHBOURS, distance_upper_bound=distance)
        paired = np.isfinite(dist[:, 0])
        near = np.zeros(len(scene) + 1, dtype=bool)  # a missing neighbour's index is len(scene)
        if k < shrink:
            near[idx[paired, 0]] = True
        else:
            near[idx[np.isfinite(dist)]] = True
        matched = np.flatnonzero(near[:-1])
        if paired.sum() < MIN_PAIRS or len(matched) < MIN_PAIRS:
            break
        if k > shrink:  # the update depends on the matched sets alone: sets met before, a cycle
            key = paired.tobytes() + near.tobytes()
            if key in met:
                x, y, z, yaw = (float(v) for v in np.mean(history[met[key] :], axis=0))
                break
            met[key] = k
        cell = FOOTPRINT_CELL if k >= shrink else 2 * FOOTPRINT_CELL
        own = _footprint_moments(seen[paired, :2], cell, footprint_radius)  # in the model frame
        there = _footprint_moments(scene[matched, :2], cell, footprint_radius)
        c, s = math.cos(yaw), math.sin(yaw)
        cx, cy = c * own.centre[0] - s * own.centre[1] + x, s * own.centre[0] + c * own.centre[1] + y
        if k < shrink:  # a wide window takes in neighbours and walls: the yaw waits for the scan
            turn = 0.0
        else:
            turn = _turn(_turned(own, yaw), there, _turned(whole, yaw))
        c, s = math.cos(turn), math.sin(turn)
        new_x = c * (x - cx) - s * (y - cy) + there.centre[0]
        new_y = s * (x - cx) + c * (y - cy) + there.centre[1]
        # z from each paired point's neighbour most nearly below or above it: on a slope (fruit)
        # the nearest neighbour lies off to the side and would close a height offset only halfway.
        below = padded[idx[paired]]  # (pairs, NEIGHBOURS, 3); a missing neighbour is at infinity
        offset = below[:, :, :2] - visible[paired, None, :2]
        upright = np.argmin((offset**2).sum(axis=2), axis=1)
        dz = below[np.arange(len(below)), upright, 2] - visible[paired, 2]
        new_z = max(z + float(np.mean(dz)), min_z)
        step = max(math.hypot(new_x - x, new_y - y), abs(new_z - z), abs(turn) * reach)
        x, y, z, yaw = float(new_x), float(new_y), float(new_z), yaw + turn
        history.append((x, y, z, yaw))
        done = k + 1
        if step < tolerance and k >= shrink:
            break
    pose = ItemPose(x, y, z, _wrap(yaw))
    fitness, rmse = _fit(seen, pose, tree, max_distance)
    return Registration(pose, fitness, rmse, done)


def _scan_yaw(seen: np.ndarray, scene: np.ndarray, pose: ItemPose, tolerance: float) -> float:
    """The yaw within ``SCAN_SPAN`` of the pose's, in ``SCAN_STEP`` steps, that lays the most of the
    model's thinned visible surface within ``tolerance`` of the scene's height map (the nearer
    to the pose's yaw among equals).

    Why a scan: the matched surfaces' moments give the yaw only once both are nearly whole; a
    window a few millimetres wide around a model turned 15 degrees off cuts both to about their
    overlap, whose axes lie between (the ICP would crawl), and a wide one takes in neighbours and
    stops at walls (it would turn the wrong way)."""
    reach = float(np.sqrt((seen[:, :2] ** 2).sum(axis=1).max())) + 0.02
    near = scene[(np.abs(scene[:, 0] - pose.x) < reach) & (np.abs(scene[:, 1] - pose.y) < reach)]
    if len(near) < MIN_PAIRS:
        return pose.yaw
    top, lo = _height_map(near, SEARCH_CELL)
    points = _thin(seen, SEARCH_CELL)
    offsets = np.arange(-SCAN_SPAN, SCAN_SPAN + 1e-9, SCAN_STEP)
    yaws = pose.yaw + offsets
    c, s = np.cos(yaws)[:, None], np.sin(yaws)[:, None]
    xy = np.stack(
        [c * points[:, 0] - s * points[:, 1] + pose.x, s * points[:, 0] + c * points[:, 1] + pose.y], axis=-1
    )
    score = (np.abs(_lookup(top, lo, SEARCH_CELL, xy) - points[:, 2] - pose.z) < tolerance).sum(axis=1)
    return float(yaws[np.lexsort((np.abs(offsets), -score))[0]])


def _fit(seen: np.ndarray, pose: ItemPose, tree: cKDTree, max_distance: float) -> tuple[float, float]:
    """Fitness and rmse (see Registration) of the visible model points at a pose."""
    if len(seen) == 0:
        return 0.0, math.inf
    dist, _ = tree.query(place(seen, pose), distance_upper_bound=max_distance)
    inlier = np.isfinite(dist)
    rmse = float(np.sqrt(np.mean(dist[inlier] ** 2))) if inlier.any() else math.inf
    return float(inlier.mean()), rmse


def _height_map(scene: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(Top z per xy cell, -inf where none; the grid's lower corner). A cell no point fell in (a
    camera cloud is a random subset of the pixels) takes its neighbours' top."""
    lo = scene[:, :2].min(axis=0)
    ij = np.floor((scene[:, :2] - lo) / cell).astype(np.int64)
    top = np.full(tuple(ij.max(axis=0) + 1), -np.inf)
    np.maximum.at(top, (ij[:, 0], ij[:, 1]), scene[:, 2])
    filled = ndimage.maximum_filter(top, size=3, mode="constant", cval=-np.inf)
    return np.where(np.isfinite(top), top, filled), lo


def _lookup(top: np.ndarray, lo: np.ndarray, cell: float, xy: np.ndarray) -> np.ndarray:
    """The height map at xy points (any leading shape); -inf outside it."""
    ij = np.floor((xy - lo) / cell).astype(np.int64)
    i = np.clip(ij[..., 0], 0, top.shape[0] - 1)
    j = np.clip(ij[..., 1], 0, top.shape[1] - 1)
    inside = (i == ij[..., 0]) & (j == ij[..., 1])
    return np.where(inside, top[i, j], -np.inf)


def _starts(above: np.ndarray, spacing: float, cell: float = 0.01) -> np.ndarray:
    """Start positions: the centroid of each connected patch of above-floor points (on a ``cell``
    grid), and the centres of the cells of a ``spacing`` grid holding some (items that touch make
    one patch, and an item need not be centred on its patch)."""
    ij = np.floor(above[:, :2] / cell).astype(np.int64)
    ij -= ij.min(axis=0)
    grid = np.zeros(tuple(ij.max(axis=0) + 1), dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
    label = labels[ij[:, 0], ij[:, 1]]
    count = np.bincount(label, minlength=n + 1)[1:]
    sums = np.stack([np.bincount(label, weights=above[:, a], minlength=n + 1)[1:] for a in (0, 1)], axis=1)
    centroids = sums[count >= 5] / count[count >= 5, None]
    coarse = np.floor(above[:, :2] / spacing).astype(np.int64)
    cells, hits = np.unique(coarse, axis=0, return_counts=True)
    return np.concatenate([centroids, (cells[hits >= 3] + 0.5) * spacing])


def _thin(xyz: np.ndarray, cell: float) -> np.ndarray:
    """One point per 3-D voxel (the first in the cloud's order): an even, deterministic subset."""
    keys = np.floor(xyz / cell).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return xyz[np.sort(first)]


def _same_start(p: np.ndarray, q: np.ndarray, span: float) -> bool:
    """Two starts within 1 cm and 0.2 rad (yaws modulo ``span``) of each other."""
    d = (p[3] - q[3]) % span
    return math.hypot(p[0] - q[0], p[1] - q[1]) < 0.01 and min(d, span - d) < 0.2


def search_item(
    model_xyz: np.ndarray,
    scene_xyz: np.ndarray,
    *,
    region: np.ndarray | None = None,
    yaw_steps: int = 8,
    max_distance: float = 0.02,
    seeds: np.ndarray | None = None,
    yaw_span: float = math.pi,
    refine: int = 2,
    min_z: float = MIN_Z,
) -> Registration:
    """Find an item whose pose is unknown (one a reset put in): a coarse global search, then
    ``register_item`` from its ``refine`` best distinct starts; returns the best refinement
    (highest fitness, then lowest rmse).

    ``region``: mask of the scene points that may belong to this item (default all; e.g. those no
    located item ``explained``); only they are matched. Starts: the centroids of the patches of
    region points above the floor, and a grid over those points (a third of the item's smaller
    side, 1 to 2 cm: well within ``register_item``'s reach), or the (k, 2) xy ``seeds`` given;
    each at ``yaw_steps`` yaws over [0, ``yaw_span``) (a half turn, as boxes, cans and fruit look
    the same from above after one; give 2 pi for an item that does not) and at the height that
    puts the model's top on the scene's top within 1 cm. Starts are scored without ICP, on a
    height map of the region: the share of a thinned visible model within half ``max_distance``
    of the map's top. An empty region gives a zero-fitness registration at the origin."""
    model = np.asarray(model_xyz, dtype=np.float64).reshape(-1, 3)
    scene = np.asarray(scene_xyz, dtype=np.float64).reshape(-1, 3)
    if region is not None:
        scene = scene[np.asarray(region, dtype=bool)]
    nothing = Registration(ItemPose(0.0, 0.0, 0.0, 0.0), 0.0, math.inf, 0)
    if len(scene) < MIN_PAIRS or len(model) == 0:
        return nothing
    height = float(model[:, 2].max())
    extent = model[:, :2].max(axis=0) - model[:, :2].min(axis=0)
    if seeds is None:
        above = scene[scene[:, 2] > ABOVE_FLOOR]
        if len(above) < MIN_PAIRS:  # nothing above the floor: start over the whole region
            above = scene
        xy = _starts(above, spacing=min(0.02, max(0.01, float(extent.min()) / 3)))
    else:
        xy = np.asarray(seeds, dtype=np.float64).reshape(-1, 2)
    if len(xy) == 0:
        return nothing
    top, lo = _height_map(scene, SEARCH_CELL)
    reach = int(round(0.01 / SEARCH_CELL))
    local_top = ndimage.maximum_filter(top, size=2 * reach + 1, mode="constant", cval=-np.inf)
    base = _lookup(local_top, lo, SEARCH_CELL, xy) - height
    base = np.where(np.isfinite(base), np.maximum(base, min_z), min_z)
    visible = model[visible_from_above(model, visibility_cell(model))]
    shape = _footprint_moments(visible[:, :2], 2 * FOOTPRINT_CELL, 2.5 * _model_spacing(model))
    if _round(shape):
        yaw_steps = 1  # a round footprint: the ICP keeps the yaw it starts at, and any will do
    yaws = np.arange(yaw_steps) * (yaw_span / yaw_steps)
    starts = np.column_stack(
        [np.repeat(xy, len(yaws), axis=0), np.repeat(base, len(yaws)), np.tile(yaws, len(xy))]
    )
    points = _thin(visible, max(math.sqrt(extent[0] * extent[1] / 100), SEARCH_CELL))
    c, s = np.cos(starts[:, 3])[:, None], np.sin(starts[:, 3])[:, None]
    px = c * points[:, 0] - s * points[:, 1] + starts[:, :1]
    py = s * points[:, 0] + c * points[:, 1] + starts[:, 1:2]
    seen = _lookup(top, lo, SEARCH_CELL, np.stack([px, py], axis=-1))
    score = (np.abs(seen - points[:, 2] - starts[:, 2:3]) < max_distance / 2).mean(axis=1)
    chosen: list[np.ndarray] = []
    for i in np.lexsort((np.arange(len(starts)), -score)):
        if not any(_same_start(starts[i], q, yaw_span) for q in chosen):
            chosen.append(starts[i])
            if len(chosen) == refine:
                break
    tree = cKDTree(scene)
    refined = [
        register_item(
            model,
            scene,
            ItemPose(*(float(v) for v in p)),
            max_distance=max_distance,
            scene_tree=tree,
            min_z=min_z,
        )
        for p in chosen
    ]
    # each refinement scored once (agreement builds a height map of the scene); the first best wins
    return max([nothing, *refined], key=lambda r: (agreement(r, model, scene), -r.rmse))


def seen_through(
    model_xyz: np.ndarray,
    pose: ItemPose,
    scene_xyz: np.ndarray,
    *,
    cell: float = SEARCH_CELL,
    tolerance: float = 0.012,
) -> float:
    """Share of the placed model's footprint (its cells seen from above) where the scene's top lies
    more than ``tolerance`` below the model's top: the camera sees past where the model would be,
    so it is not there. Fitness alone cannot tell: a low item (a banana) fits any flat top it lies
    on within the pair distance. Only the footprint's inner cells count (each of its four neighbours
    in the footprint too): a border cell also holds the floor beside the item."""
    scene = np.asarray(scene_xyz, dtype=np.float64).reshape(-1, 3)
    if len(scene) == 0:
        return 0.0
    placed = place(model_xyz, pose)
    ij = np.floor(placed[:, :2] / cell).astype(np.int64)
    cells, inverse = np.unique(ij, axis=0, return_inverse=True)
    model_top = np.full(len(cells), -np.inf)
    np.maximum.at(model_top, inverse.reshape(-1), placed[:, 2])
    occupied = {(int(i), int(j)) for i, j in cells}
    steps = ((1, 0), (-1, 0), (0, 1), (0, -1))
    inner = np.array([all((int(i) + di, int(j) + dj) in occupied for di, dj in steps) for i, j in cells])
    if not inner.any():
        return 0.0
    cells, model_top = cells[inner], model_top[inner]
    top, lo = _height_map(scene, cell)
    scene_top = _lookup(top, lo, cell, (cells + 0.5) * cell)
    known = np.isfinite(scene_top)
    if not known.any():
        return 0.0
    return float(np.mean(scene_top[known] < model_top[known] - tolerance))


def agreement(r: Registration, model_xyz: np.ndarray, scene_xyz: np.ndarray) -> float:
    """How well a registration agrees with the cloud: its fitness, less the share of its footprint
    the camera sees through (``seen_through``)."""
    if r.fitness <= 0.0:
        return 0.0
    return r.fitness * (1.0 - seen_through(model_xyz, r.pose, scene_xyz))


def explained(scene_xyz: np.ndarray, placed_models: list[np.ndarray], distance: float = 0.01) -> np.ndarray:
    """Mask of the scene points within ``distance`` of a placed model point (every model point, seen
    or not: a point on an item's side is explained too). What it leaves is what the record of items
    does not explain: an item the twin has not located yet, or one that moved."""
    scene = np.asarray(scene_xyz, dtype=np.float64).reshape(-1, 3)
    models = [np.asarray(m, dtype=np.float64).reshape(-1, 3) for m in placed_models]
    models = [m for m in models if len(m)]
    if not models or len(scene) == 0:
        return np.zeros(len(scene), dtype=bool)
    dist, _ = cKDTree(np.concatenate(models)).query(scene, distance_upper_bound=distance)
    return np.isfinite(dist)
