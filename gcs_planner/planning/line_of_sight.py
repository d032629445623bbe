"""Urban line of sight: which (observer, target) segments pass through a building.

:class:`LineOfSight` answers one vectorised question: of M segments (observer,
target), which pass through a building?  Every backend answers the same
question:

    segment j is *blocked* when the open segment from ``targets[j]`` to
    ``origins[j]``, trimmed by :data:`END_CLEARANCE_M` at both ends, meets the
    inside of a building.

The trimming makes the ends themselves never count: a target standing on a
roof or at the foot of a wall, or an observer touching a facade, is not hidden
by that surface.  A segment that only grazes a face, edge or corner (touches the
boundary without entering the inside) is not blocked by the exact backend; the
ray-casting backends agree with it except on a set of segments of measure zero
(the test suite checks agreement on >= 99.9 % of random segments).

Backends:

``embree``
    Intel Embree through ``embreex``: an occlusion ray from the target towards
    the observer with its far distance set to the trimmed segment length, so
    hits beyond the observer are never reported.  Works for any mesh.
``numpy``
    Exact 2.5-D test for extruded footprints: each footprint is split into
    convex pieces (itself when convex, else its constrained Delaunay
    triangles), and the segment is clipped against each prism
    ``{inside the footprint, 0 < z < height}`` (Cyrus-Beck), after a bounding-box
    broad phase.  Only for cities made of footprints.
``trimesh``
    trimesh's pure-numpy ray-triangle intersector (nearest hit compared with
    the segment length); slow, for meshes when embreex is missing.
``auto``
    ``embree`` when embreex imports, else ``numpy`` when the city is only
    footprints, else ``trimesh``.

The camera model that uses it is :mod:`.camera`.  Pure: arrays and
dataclasses in, arrays out.
"""

from __future__ import annotations

__all__ = ["BACKENDS", "END_CLEARANCE_M", "LineOfSight", "embree_available"]

from collections.abc import Sequence
from typing import Any

import numpy as np
import trimesh
from shapely.geometry import Polygon
from shapely.geometry.polygon import orient

from ..errors import InputError
from ..model import Building
from .city import city_mesh, triangulate_footprint

BACKENDS = ("auto", "embree", "numpy", "trimesh")
"""Accepted values of ``LineOfSight.from_buildings(..., backend=)``."""

END_CLEARANCE_M = 1e-3
"""Length trimmed off both ends of every segment before testing it, m."""

_AABB_PAD_M = 1e-3  # the scene box is grown by this before clipping segments to it
_CHUNK = 1 << 20  # segments per embree call (bounds temporary memory)
_NUMPY_CHUNK = 4096  # segments per broad-phase block of the numpy backend

try:  # embreex is optional: wheels exist for x86_64 only
    from embreex import rtcore_scene as _rtcore_scene
    from embreex.mesh_construction import TriangleMesh as _EmbreeTriangleMesh
except ImportError:  # pragma: no cover - depends on the platform
    _rtcore_scene = None
    _EmbreeTriangleMesh = None


def embree_available() -> bool:
    """Whether the embree backend can be used on this machine."""
    return _rtcore_scene is not None


# --------------------------------------------------------------------------- line of sight


class LineOfSight:
    """Vectorised segment-blocking queries against a city.

    Build it with :meth:`from_buildings`.

    Attributes
    ----------
    backend : str
        ``embree``, ``numpy`` or ``trimesh`` (never ``auto``).
    mesh : trimesh.Trimesh
        The whole city as triangles, local ENU m (possibly empty).
    height_max_m : float
        Highest point of the city (0 for an empty city), m.
    """

    __slots__ = ("_bounds", "_embree", "_pieces", "_shift", "_trimesh_ray", "backend", "height_max_m", "mesh")

    def __init__(self, mesh: trimesh.Trimesh, backend: str, pieces: _Prisms | None) -> None:
        self.mesh = mesh
        self.backend = backend
        self._pieces = pieces
        self._embree: Any = None
        self._trimesh_ray: Any = None
        empty = len(mesh.faces) == 0
        self._bounds = None if empty else np.asarray(mesh.bounds, dtype=float)
        self.height_max_m = 0.0 if empty else float(mesh.bounds[1][2])
        self._shift = np.zeros(3) if empty else np.asarray(mesh.bounds, dtype=float).mean(axis=0)
        if empty:
            return
        if backend == "embree":
            scene = _rtcore_scene.EmbreeScene(robust=True)
            vertices = (np.asarray(mesh.vertices, dtype=float) - self._shift).astype(np.float32)
            _EmbreeTriangleMesh(scene=scene, vertices=vertices, indices=np.asarray(mesh.faces, dtype=np.int32))
            self._embree = scene
        elif backend == "trimesh":
            from trimesh.ray.ray_triangle import RayMeshIntersector

            self._trimesh_ray = RayMeshIntersector(mesh)

    @classmethod
    def from_buildings(
        cls,
        buildings: Sequence[Building],
        *,
        mesh: trimesh.Trimesh | None = None,
        backend: str = "auto",
    ) -> LineOfSight:
        """Line of sight over extruded footprints plus an optional loaded mesh.

        Parameters
        ----------
        buildings : sequence of Building
            Footprints extruded from z = 0 to their heights.
        mesh : trimesh.Trimesh, optional
            Any further city geometry in local ENU m (see
            :func:`gcs_planner.city_io.load_mesh_file`).
        backend : {"auto", "embree", "numpy", "trimesh"}

        Returns
        -------
        LineOfSight

        Raises
        ------
        InputError
            Unknown backend; ``embree`` asked for but embreex is missing;
            ``numpy`` asked for with a mesh that is not footprints; an unusable
            footprint or height.
        """
        if backend not in BACKENDS:
            raise InputError(f"line-of-sight backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        has_mesh = mesh is not None and len(mesh.faces) > 0
        if backend == "auto":
            backend = "embree" if embree_available() else ("trimesh" if has_mesh else "numpy")
        if backend == "embree" and not embree_available():
            raise InputError("line-of-sight backend 'embree' needs the embreex package, which is not installed")
        if backend == "numpy" and has_mesh:
            raise InputError(
                "line-of-sight backend 'numpy' handles extruded footprints only; a loaded mesh needs 'embree' or 'trimesh'"
            )
        city = city_mesh(buildings, mesh if has_mesh else None)
        pieces = _Prisms.from_buildings(buildings) if backend == "numpy" else None
        return cls(city, backend, pieces)

    def blocked(self, origins: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Which segments pass through a building.

        Parameters
        ----------
        origins : (M, 3) float, ENU m
            Observer ends (the UAVs).
        targets : (M, 3) float, ENU m
            Target ends; rays are cast from here towards the observer.

        Returns
        -------
        (M,) bool
            True where a building lies strictly between the two ends (see the
            module docstring for the exact rule).

        Raises
        ------
        InputError
            Shapes disagree or a coordinate is not finite.
        """
        o = np.asarray(origins, dtype=float)
        t = np.asarray(targets, dtype=float)
        if o.ndim != 2 or o.shape[-1] != 3 or o.shape != t.shape:
            raise InputError(f"origins {o.shape} and targets {t.shape} must both be (M, 3)")
        if not (np.isfinite(o).all() and np.isfinite(t).all()):
            raise InputError("line-of-sight segments have non-finite (NaN or infinite) coordinates")
        d = o - t
        return self._blocked_rays(t, d, np.sqrt(np.einsum("mk,mk->m", d, d)))

    def blocked_pairs(self, origins: np.ndarray, targets: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Blocking of every (origin, target) pair, in one batch.

        The same rule as :meth:`blocked`, for the a * n segments between ``a``
        observers and ``n`` targets, without forming the pair arrays in float64.

        Parameters
        ----------
        origins : (a, 3) float, ENU m
        targets : (n, 3) float, ENU m
        mask : (a, n) bool, optional
            Only these pairs are tested; the others come back False.

        Returns
        -------
        (a, n) bool
        """
        o = np.asarray(origins, dtype=float)
        t = np.asarray(targets, dtype=float)
        if o.ndim != 2 or o.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
            raise InputError(f"origins {o.shape} and targets {t.shape} must be (a, 3) and (n, 3)")
        if not (np.isfinite(o).all() and np.isfinite(t).all()):
            raise InputError("line-of-sight segments have non-finite (NaN or infinite) coordinates")
        shape = (len(o), len(t))
        if mask is not None:
            mask = np.asarray(mask, dtype=bool)
            if mask.shape != shape:
                raise InputError(f"mask {mask.shape} must be {shape}")
            if mask.all():
                mask = None
        out = np.zeros(shape, dtype=bool)
        if self._bounds is None or 0 in shape:
            return out
        if self.backend != "embree":
            if mask is None:
                return self.blocked(np.repeat(o, len(t), axis=0), np.tile(t, (len(o), 1))).reshape(shape)
            ai, ti = np.nonzero(mask)
            out[ai, ti] = self.blocked(o[ai], t[ti])
            return out
        o32 = (o - self._shift).astype(np.float32)
        t32 = (t - self._shift).astype(np.float32)
        d = o32[:, None, :] - t32[None, :, :]
        base = np.broadcast_to(t32[None, :, :], (*shape, 3))
        if mask is None:
            d, base = d.reshape(-1, 3), base.reshape(-1, 3)
        else:
            d, base = d[mask], base[mask]
        hit = self._embree_f32(base, d)
        if mask is None:
            return hit.reshape(shape)
        out[mask] = hit
        return out

    def _embree_f32(self, base: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Embree occlusion of float32 segments ``base -> base + d`` in the shifted frame."""
        length = np.sqrt(np.einsum("mk,mk->m", d, d))
        with np.errstate(divide="ignore"):
            t0 = np.minimum(np.float32(END_CLEARANCE_M) / length, np.float32(0.5))
        far = np.float32(1.0) - 2.0 * t0
        out = np.empty(len(d), dtype=bool)
        for s in range(0, len(d), _CHUNK):
            sl = slice(s, s + _CHUNK)
            start = t0[sl, None] * d[sl]
            start += base[sl]
            hits = self._embree.run(start, np.ascontiguousarray(d[sl]), dists=far[sl], query="OCCLUDED")
            np.equal(hits, 0, out=out[sl])
        out[far <= 0] = False
        return out

    def _blocked_rays(self, t: np.ndarray, d: np.ndarray, length: np.ndarray) -> np.ndarray:
        """Blocking of segments ``t -> t + d`` of the given lengths (checked inputs)."""
        if self._bounds is None or len(t) == 0:
            return np.zeros(len(t), dtype=bool)
        with np.errstate(divide="ignore"):
            t0 = np.minimum(END_CLEARANCE_M / length, 0.5)  # zero length -> empty range
        t1 = 1.0 - t0
        if self.backend == "embree":  # the BVH culls far parts of rays as fast as a box clip would
            return self._blocked_embree(t, d, t0, t1)
        t0, t1 = _clip_to_box(t, d, self._bounds, t0, t1)
        out = np.zeros(len(t), dtype=bool)
        live = np.flatnonzero(t0 < t1)
        if len(live) == 0:
            return out
        t, d, t0, t1 = t[live], d[live], t0[live], t1[live]
        if self.backend == "numpy":
            assert self._pieces is not None
            out[live] = self._pieces.blocked(t, d, t0, t1)
        else:
            out[live] = self._blocked_trimesh(t, d, t0, t1)
        return out

    def _blocked_embree(self, t: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        out = np.empty(len(t), dtype=bool)
        for s in range(0, len(t), _CHUNK):
            sl = slice(s, s + _CHUNK)
            start = t0[sl, None] * d[sl]
            start += t[sl]
            start -= self._shift
            far = np.maximum(t1[sl] - t0[sl], 0.0)
            hits = self._embree.run(
                start.astype(np.float32), d[sl].astype(np.float32), dists=far.astype(np.float32), query="OCCLUDED"
            )
            np.equal(hits, 0, out=out[sl])
        out[t1 <= t0] = False
        return out

    def _blocked_trimesh(self, t: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        length = np.linalg.norm(d, axis=1)
        start = t + t0[:, None] * d
        locations, index_ray, _ = self._trimesh_ray.intersects_location(start, d / length[:, None], multiple_hits=True)
        out = np.zeros(len(t), dtype=bool)
        if len(index_ray):
            dist = np.linalg.norm(locations - start[index_ray], axis=1)
            hit = dist < (t1 - t0)[index_ray] * length[index_ray]
            out[index_ray[hit]] = True
        return out


def _clip_to_box(
    p: np.ndarray, d: np.ndarray, bounds: np.ndarray, t0: np.ndarray, t1: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Narrow the parameter range (t0, t1) of ``p + s d`` to the grown box.

    Returns new ``(t0, t1)``, each (M,); the range is empty where ``t0 >= t1``.
    """
    t0, t1 = t0.copy(), t1.copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            inv = 1.0 / d[:, k]
            a = (bounds[0, k] - _AABB_PAD_M - p[:, k]) * inv
            b = (bounds[1, k] + _AABB_PAD_M - p[:, k]) * inv
            # fmin/fmax skip the NaN of 0 * inf (a point on a face of the box, parallel to it)
            np.fmax(t0, np.fmin(a, b), out=t0)
            np.fmin(t1, np.fmax(a, b), out=t1)
    return t0, t1


class _Prisms:
    """Convex prisms of the exact numpy backend.

    Attributes
    ----------
    edge_a : (P, E, 2) float
        A point of every edge line (edges padded by repeating one).
    edge_n : (P, E, 2) float
        Outward normals of the edges (unit length).
    height : (P,) float
    box : (P, 4) float
        x_min, y_min, x_max, y_max of each piece.
    """

    __slots__ = ("box", "edge_a", "edge_n", "height")

    def __init__(self, pieces: list[np.ndarray], heights: list[float]) -> None:
        n_edges = max((len(p) for p in pieces), default=3)
        self.edge_a = np.zeros((len(pieces), n_edges, 2))
        self.edge_n = np.zeros((len(pieces), n_edges, 2))
        for i, ring in enumerate(pieces):
            a = ring
            b = np.roll(ring, -1, axis=0)
            e = b - a
            n = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.linalg.norm(e, axis=1)[:, None]
            pad = n_edges - len(ring)
            self.edge_a[i] = np.vstack([a, np.repeat(a[-1:], pad, axis=0)])
            self.edge_n[i] = np.vstack([n, np.repeat(n[-1:], pad, axis=0)])
        self.height = np.asarray(heights, dtype=float)
        self.box = np.array([[*p.min(axis=0), *p.max(axis=0)] for p in pieces]).reshape(-1, 4)

    @classmethod
    def from_buildings(cls, buildings: Sequence[Building]) -> _Prisms:
        pieces: list[np.ndarray] = []
        heights: list[float] = []
        for b in buildings:
            poly = orient(Polygon(b.footprint_m))
            ring = _distinct_ring(np.asarray(poly.exterior.coords)[:-1])
            if len(ring) >= 3 and poly.convex_hull.area - poly.area <= 1e-9 * max(poly.area, 1.0):
                pieces.append(ring)
                heights.append(b.height_m)
                continue
            try:
                vertices, faces = triangulate_footprint(b.footprint_m)
            except InputError as exc:
                raise InputError(f"building {b.name or '?'}: {exc}") from None
            for f in faces:
                pieces.append(vertices[f])
                heights.append(b.height_m)
        return cls(pieces, heights)

    def blocked(self, p: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        """Exact 2.5-D blocking of ``p + s d`` for s in the open range (t0, t1)."""
        out = np.zeros(len(p), dtype=bool)
        if len(self.height) == 0:
            return out
        for s in range(0, len(p), _NUMPY_CHUNK):
            sl = slice(s, s + _NUMPY_CHUNK)
            out[sl] = self._blocked_chunk(p[sl], d[sl], t0[sl], t1[sl])
        return out

    def _blocked_chunk(self, p: np.ndarray, d: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
        # z slab 0 < z < height, per (segment, piece)
        pz, dz = p[:, 2:3], d[:, 2:3]
        h = self.height[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            za = -pz / dz
            zb = (h - pz) / dz
        flat = dz == 0
        in_slab = (pz > 0) & (pz < h)
        lo = np.where(flat, np.where(in_slab, -np.inf, np.inf), np.minimum(za, zb))
        hi = np.where(flat, np.where(in_slab, np.inf, -np.inf), np.maximum(za, zb))
        lo = np.maximum(lo, t0[:, None])
        hi = np.minimum(hi, t1[:, None])
        # broad phase: bounding box of the sub-segment against the piece's box
        with np.errstate(invalid="ignore"):  # inf * 0 on empty slabs: NaN fails every test below
            xa, xb = p[:, 0:1] + lo * d[:, 0:1], p[:, 0:1] + hi * d[:, 0:1]
            ya, yb = p[:, 1:2] + lo * d[:, 1:2], p[:, 1:2] + hi * d[:, 1:2]
            cand = (
                (lo < hi)
                & (np.minimum(xa, xb) <= self.box[None, :, 2])
                & (np.maximum(xa, xb) >= self.box[None, :, 0])
                & (np.minimum(ya, yb) <= self.box[None, :, 3])
                & (np.maximum(ya, yb) >= self.box[None, :, 1])
            )
        si, pi = np.nonzero(cand)
        out = np.zeros(len(p), dtype=bool)
        if len(si) == 0:
            return out
        # narrow phase: Cyrus-Beck against the piece's edge half-planes n . (x - a) < 0
        n = self.edge_n[pi]  # (c, E, 2)
        rel = p[si, None, :2] - self.edge_a[pi]
        num = np.einsum("cek,cek->ce", n, rel)
        den = np.einsum("cek,ck->ce", n, d[si, :2])
        with np.errstate(divide="ignore", invalid="ignore"):
            cross = -num / den
        enter = np.where(den < 0, cross, -np.inf).max(axis=1)
        leave = np.where(den > 0, cross, np.inf).min(axis=1)
        outside = ((den == 0) & (num >= 0)).any(axis=1)
        ok = ~outside & (np.maximum(enter, lo[si, pi]) < np.minimum(leave, hi[si, pi]))
        out[si[ok]] = True
        return out


def _distinct_ring(ring: np.ndarray) -> np.ndarray:
    """Drop repeated consecutive vertices of an open ring."""
    keep = np.linalg.norm(ring - np.roll(ring, 1, axis=0), axis=1) > 1e-12
    return ring[keep]
