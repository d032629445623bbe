"""City model: random cities like the paper's, point-in-building tests, and
the city as one triangle mesh.

Pure: footprints in local ENU metres in, arrays and meshes out; randomness only
from the ``Generator`` argument.  Reading mesh files is in
:mod:`gcs_planner.city_io`.
"""

from __future__ import annotations

__all__ = [
    "FreeGround",
    "buildings_containing",
    "city_mesh",
    "footprint_problem",
    "mesh_problems",
    "random_buildings",
    "sample_free_ground",
    "search_grid",
    "tall_buildings",
    "triangulate_footprint",
    "uniform_points",
]

import threading
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
import shapely
import trimesh
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient
from shapely.validation import explain_validity

from ..errors import InputError
from ..model import Area, Building


def footprint_problem(footprint_m: Sequence[Sequence[float]]) -> str | None:
    """Why a footprint is not a usable simple polygon, or None when it is.

    Parameters
    ----------
    footprint_m : (k, 2) float, ENU m

    Returns
    -------
    str or None
        e.g. ``has 2 points, needs at least 3`` or ``is self-intersecting at (70, 90)``.
    """
    pts = np.asarray(footprint_m, dtype=float).reshape(-1, 2)
    if len(pts) >= 2 and np.array_equal(pts[0], pts[-1]):
        pts = pts[:-1]
    if len(pts) < 3:
        return f"has {len(pts)} distinct points, needs at least 3"
    poly = Polygon(pts)
    if not poly.is_valid and poly.length > 0 and not _collinear(pts):
        reason = explain_validity(poly)
        if "Self-intersection" in reason or "Ring Self-intersection" in reason:
            where = reason[reason.find("[") :] if "[" in reason else ""
            return f"is self-intersecting {where}".strip()
        return f"is not a simple polygon ({reason})"
    if poly.area <= 0.0 or not poly.is_valid:
        return "has zero area (its points are collinear)"
    return None


def _collinear(pts: np.ndarray) -> bool:
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    return bool(sv[-1] <= 1e-9 * max(sv[0], 1e-300))


_TREES: OrderedDict[int, tuple[Sequence[Building], shapely.STRtree]] = OrderedDict()
_TREES_KEPT = 16
_MISSES_IN_A_ROW = 100  # random_buildings gives up after this many times max_attempts candidates in a row did not fit
_TREES_LOCK = threading.Lock()


def _footprint_tree(buildings: Sequence[Building]) -> shapely.STRtree:
    """The STRtree of these footprints, built once per tuple of buildings.

    Planning asks the same city (and its grown footprints) hundreds of times
    per plan (every transition tried, every leg's floor); rebuilding the tree
    each time cost more than the queries at 250 buildings.  Tuples of frozen
    buildings cannot change, so the tree is kept by the tuple's identity (the
    tuple itself is held, so its id is not reused) for the last few cities.
    """
    key = id(buildings)
    with _TREES_LOCK:  # the daemon plans on a worker thread
        hit = _TREES.get(key)
        if hit is not None and hit[0] is buildings:
            _TREES.move_to_end(key)
            return hit[1]
    tree = shapely.STRtree([Polygon(b.footprint_m) for b in buildings])
    if isinstance(buildings, tuple):
        with _TREES_LOCK:
            _TREES[key] = (buildings, tree)
            while len(_TREES) > _TREES_KEPT:
                _TREES.popitem(last=False)
    return tree


def buildings_containing(buildings: Sequence[Building], points_m: np.ndarray) -> np.ndarray:
    """Index of the building each point stands inside, or -1 on free ground.

    Points on a footprint's boundary count as inside.

    Parameters
    ----------
    buildings : sequence of Building
    points_m : (n, 2) float, ENU m

    Returns
    -------
    (n,) int
    """
    p = np.asarray(points_m, dtype=float).reshape(-1, 2)
    out = np.full(len(p), -1, dtype=np.int64)
    if len(p) == 0 or not buildings:
        return out
    tree = _footprint_tree(buildings)
    pts = shapely.points(p)
    pt_idx, poly_idx = tree.query(pts, predicate="intersects")
    # later buildings do not override earlier ones: keep the first hit per point
    order = np.lexsort((poly_idx, pt_idx))
    pt_idx, poly_idx = pt_idx[order], poly_idx[order]
    first = np.ones(len(pt_idx), dtype=bool)
    first[1:] = pt_idx[1:] != pt_idx[:-1]
    out[pt_idx[first]] = poly_idx[first]
    return out


def random_buildings(
    area: Area,
    *,
    count: int,
    height_m: tuple[float, float],
    size_m: tuple[float, float],
    street_m: float,
    rng: np.random.Generator,
    max_attempts: int = 200,
) -> tuple[Building, ...]:
    """A random city like the paper's section 4: non-overlapping rectangular
    footprints inside the area, separated by streets.

    Parameters
    ----------
    area : Area
        Buildings lie wholly inside it.
    count : int
        Buildings wanted.
    height_m : (lo, hi) float, m
        Heights are uniform in this range.
    size_m : (lo, hi) float, m
        Width and depth of each footprint, each uniform in this range.
    street_m : float, m
        Minimum clear gap between any two footprints.
    rng : numpy.random.Generator
    max_attempts : int
        Placement attempts per building before giving up (all of them shared by the buildings); the search
        also gives up after ``100 * max_attempts`` attempts in a row that did not fit (the area is full:
        2,000 buildings asked of the paper's area fail in 2 s, not 10 s; no city of 100 buildings or fewer
        that the shared budget alone placed, over 150 seeds of the paper's sizes, comes out otherwise).

    Returns
    -------
    tuple of Building
        Named ``random[i]``.

    Raises
    ------
    InputError
        The area cannot hold ``count`` such buildings (the message says how many fit).
    """
    lo_s, hi_s = size_m
    placed = np.zeros((0, 4))  # x0, y0, x1, y1
    boxes: list[np.ndarray] = []
    batch = 64
    attempts = 0
    misses = 0  # candidates in a row that did not fit: a full area stops the search long before the budget
    while len(boxes) < count and attempts < max_attempts * count and misses < _MISSES_IN_A_ROW * max_attempts:
        wh = rng.uniform(lo_s, hi_s, size=(batch, 2))
        span_x = area.x_max_m - area.x_min_m - wh[:, 0]
        span_y = area.y_max_m - area.y_min_m - wh[:, 1]
        ok = (span_x >= 0) & (span_y >= 0)
        x0 = area.x_min_m + rng.uniform(0.0, 1.0, batch) * np.maximum(span_x, 0.0)
        y0 = area.y_min_m + rng.uniform(0.0, 1.0, batch) * np.maximum(span_y, 0.0)
        cands = np.stack([x0, y0, x0 + wh[:, 0], y0 + wh[:, 1]], axis=1)
        for cand, fits in zip(cands, ok, strict=True):
            attempts += 1
            misses += 1
            if not fits:
                continue
            if len(placed):
                clear = (
                    (cand[0] >= placed[:, 2] + street_m)
                    | (cand[2] + street_m <= placed[:, 0])
                    | (cand[1] >= placed[:, 3] + street_m)
                    | (cand[3] + street_m <= placed[:, 1])
                )
                if not clear.all():
                    continue
            misses = 0
            placed = np.vstack([placed, cand])
            boxes.append(cand)
            if len(boxes) == count:
                break
    if len(boxes) < count:
        raise InputError(
            f"could place only {len(boxes)} of {count} buildings {lo_s:g}-{hi_s:g} m across "
            f"with {street_m:g} m streets in the area"
        )
    heights = rng.uniform(height_m[0], height_m[1], size=count)
    return tuple(
        Building(
            footprint_m=np.array([[b[0], b[1]], [b[2], b[1]], [b[2], b[3]], [b[0], b[3]]]),
            height_m=float(h),
            name=f"random[{i}]",
        )
        for i, (b, h) in enumerate(zip(boxes, heights, strict=True))
    )


class FreeGround:
    """Free-ground queries on the union of the footprints, prepared once.

    The one free-ground test of the package: :func:`sample_free_ground` and the
    SITL world's targets (:mod:`sitl.world`) use it.

    Parameters
    ----------
    buildings : sequence of Building
    clearance_m : float
        Footprints grown by this much (0: as they are), m.

    Attributes
    ----------
    union : shapely geometry or None
        The union of the (grown) footprints; None without buildings.
    """

    __slots__ = ("union",)

    def __init__(self, buildings: Sequence[Building], *, clearance_m: float = 0.0) -> None:
        polys = [Polygon(b.footprint_m).buffer(clearance_m) if clearance_m else Polygon(b.footprint_m) for b in buildings]
        self.union = shapely.union_all(polys) if polys else None
        if self.union is not None:
            shapely.prepare(self.union)

    def outside(self, points_m: np.ndarray) -> np.ndarray:
        """Which points stand outside every footprint (a boundary counts as inside).

        Parameters
        ----------
        points_m : (n, 2) float, ENU m

        Returns
        -------
        (n,) bool
        """
        p = np.asarray(points_m, dtype=float).reshape(-1, 2)
        if self.union is None or len(p) == 0:
            return np.ones(len(p), dtype=bool)
        return ~shapely.intersects_xy(self.union, p[:, 0], p[:, 1])

    def clear_path(self, a_m: np.ndarray, b_m: np.ndarray) -> np.ndarray:
        """Which straight paths ``a[i] -> b[i]`` on the ground touch no footprint.

        Parameters
        ----------
        a_m, b_m : (n, 2) float, ENU m

        Returns
        -------
        (n,) bool
        """
        if self.union is None or len(a_m) == 0:
            return np.ones(len(a_m), dtype=bool)
        lines = shapely.linestrings(np.stack([a_m, b_m], axis=1))
        return ~shapely.intersects(lines, self.union)


def uniform_points(region: Area, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` points drawn uniformly over ``region`` (one ``rng.uniform`` call).

    Returns
    -------
    (count, 2) float, ENU m
    """
    return rng.uniform([region.x_min_m, region.y_min_m], [region.x_max_m, region.y_max_m], size=(count, 2))


def sample_free_ground(
    buildings: Sequence[Building],
    region: Area,
    count: int,
    *,
    rng: np.random.Generator,
    clearance_m: float = 0.0,
    max_rounds: int = 100,
) -> np.ndarray:
    """Uniform random points on free ground (outside every footprint).

    Parameters
    ----------
    buildings : sequence of Building
    region : Area
        Where to sample.
    count : int
    rng : numpy.random.Generator
    clearance_m : float
        Keep at least this far from any footprint.
    max_rounds : int
        Rejection rounds before giving up.

    Returns
    -------
    (count, 2) float, ENU m

    Raises
    ------
    InputError
        The region is (almost) entirely built up.
    """
    out = np.zeros((0, 2))
    ground = FreeGround(buildings, clearance_m=clearance_m)
    for _ in range(max_rounds):
        need = count - len(out)
        if need <= 0:
            break
        p = uniform_points(region, max(16, 2 * need), rng)
        p = p[ground.outside(p)]
        out = np.vstack([out, p[:need]])
    if len(out) < count:
        raise InputError(f"found free ground for only {len(out)} of {count} points: the region is built up")
    return out


def triangulate_footprint(footprint_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangulate a simple-polygon footprint (constrained Delaunay, by shapely).

    Parameters
    ----------
    footprint_m : (k, 2) float, ENU m

    Returns
    -------
    vertices : (v, 2) float, ENU m
        The footprint's distinct vertices.
    faces : (f, 3) int
        Counter-clockwise triangles indexing ``vertices``; they tile the footprint.

    Raises
    ------
    InputError
        The footprint is not a usable simple polygon.
    """
    problem = footprint_problem(footprint_m)
    if problem:
        raise InputError(f"footprint {problem}")
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(orient(Polygon(footprint_m))))
    corners = np.stack([shapely.get_coordinates(t)[:3] for t in tris])  # (f, 3, 2)
    vertices, inverse = np.unique(corners.reshape(-1, 2), axis=0, return_inverse=True)
    faces = inverse.reshape(-1, 3)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    cw = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) < 0
    faces[cw] = faces[cw][:, ::-1]
    return vertices, faces


def city_mesh(buildings: Sequence[Building], extra_mesh: trimesh.Trimesh | None = None) -> trimesh.Trimesh:
    """The city as one triangle mesh in local ENU metres.

    Every footprint is triangulated (:func:`triangulate_footprint`) and extruded
    from the ground (z = 0) to its height with
    :func:`trimesh.creation.extrude_triangulation`; the prisms are merged with
    ``extra_mesh`` (a loaded city model, already in ENU metres), if any.

    Parameters
    ----------
    buildings : sequence of Building
    extra_mesh : trimesh.Trimesh, optional

    Returns
    -------
    trimesh.Trimesh
        Possibly empty (no faces) when there is nothing to build.

    Raises
    ------
    InputError
        A footprint is unusable or a height is not a positive finite number.
    """
    parts: list[trimesh.Trimesh] = []
    for b in buildings:
        if not (np.isfinite(b.height_m) and b.height_m > 0):
            raise InputError(f"building {b.name or '?'}: height must be a positive number, got {b.height_m!r}")
        try:
            vertices, faces = triangulate_footprint(b.footprint_m)
        except InputError as exc:
            raise InputError(f"building {b.name or '?'}: {exc}") from None
        parts.append(trimesh.creation.extrude_triangulation(vertices, faces, b.height_m))
    if extra_mesh is not None and len(extra_mesh.faces):
        parts.append(extra_mesh)
    if not parts:
        return trimesh.Trimesh(vertices=np.zeros((0, 3)), faces=np.zeros((0, 3), dtype=np.int64))
    return parts[0].copy() if len(parts) == 1 else trimesh.util.concatenate(parts)


def mesh_problems(mesh: trimesh.Trimesh) -> tuple[str, ...]:
    """What is odd about a loaded city mesh, as warnings (empty when nothing is).

    Line of sight works on any triangle soup, so none of these is an error:
    an open (not watertight) mesh still blocks where its surfaces are.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        In local ENU metres.

    Returns
    -------
    tuple of str
    """
    out: list[str] = []
    if len(mesh.faces) and not mesh.is_watertight:
        out.append(
            "the mesh is not watertight: line of sight uses its surfaces as they are, "
            "and points cannot be tested for being inside it"
        )
    if len(mesh.vertices) and mesh.bounds[0][2] < -1.0:
        out.append(f"the mesh reaches {-mesh.bounds[0][2]:.1f} m below the ground (z = 0): is it in local ENU metres?")
    return tuple(out)


def tall_buildings(buildings: Sequence[Building], altitude_m: float) -> tuple[int, ...]:
    """Indices of the buildings at least as tall as the flight altitude.

    Parameters
    ----------
    buildings : sequence of Building
    altitude_m : float, m

    Returns
    -------
    tuple of int
    """
    return tuple(i for i, b in enumerate(buildings) if b.height_m >= altitude_m)


def search_grid(buildings: Sequence[Building], area: Area, spacing_m: float) -> np.ndarray:
    """Points ``spacing_m`` apart on the area's free ground (the cameras' search points).

    A square grid centred in the area, without the points inside a footprint.

    Parameters
    ----------
    buildings : sequence of Building
    area : Area
    spacing_m : float, m

    Returns
    -------
    (p, 2) float, ENU m
    """
    if not spacing_m > 0:
        raise InputError(f"search spacing {spacing_m!r} m must be positive")

    def axis(lo: float, hi: float) -> np.ndarray:
        k = int((hi - lo) // spacing_m)
        return 0.5 * (lo + hi) + spacing_m * (np.arange(k + 1) - 0.5 * k)

    gx, gy = np.meshgrid(axis(area.x_min_m, area.x_max_m), axis(area.y_min_m, area.y_max_m), indexing="xy")
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    return pts[FreeGround(buildings).outside(pts)]
