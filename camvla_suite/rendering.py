"""Fast offscreen rendering for robosuite tasks: decimated visual meshes, no mirror passes.

MuJoCo's software rasteriser spends almost all of a small offscreen frame on the high-poly visual
meshes of the robots (~170k triangles for Lift/Panda) and on the extra mirrored pass it draws for
every reflective plane or box. :func:`apply_fast_rendering` edits a robosuite task model *before* it
is compiled so that

* meshes drawn only by visual geoms are replaced by decimated copies (seam-welded, quadric
  decimated, checked against the original surface, with crease-aware normals), kept in a disk
  cache keyed by the source file's content so that this is a one-off cost, and
* materials of plane and box geoms lose their reflectance.

Physics is untouched by construction: a mesh is only swapped where it is drawn by geoms that neither
collide (``contype = conaffinity = 0``) nor contribute to their body's inertia (robosuite compiles
with ``inertiagrouprange="0 0"`` and puts visual geoms in group 1). When a mesh is shared by such a
visual geom and a collision geom (Jaco, Kinova3 and most objects do that), the visual geoms are
pointed at a new mesh asset and the collision geom keeps the original.

Example:
    >>> env = robosuite.make("Lift", robots="Panda", ...)      # doctest: +SKIP
    >>> report = apply_fast_rendering(env.model)               # doctest: +SKIP
    >>> env.reset_from_xml_string(env.model.get_xml())         # doctest: +SKIP
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import logging
import math
import os
import re
import struct
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np

logger = logging.getLogger(__name__)

#: Bump when the decimation output changes for the same input, so stale cache files are not reused.
FORMAT_VERSION = 1

#: Default face budget of all visual mesh instances in a scene (each geom drawing a mesh counts).
DEFAULT_TARGET_FACES = 15_000

#: Default size under which a mesh is left alone (decimating it saves too little to matter).
DEFAULT_MIN_FACES = 400

#: Default fewest faces a mesh's share of the budget is rounded up to.
DEFAULT_FLOOR_FACES = 120

#: Default start size of the offscreen framebuffer (robosuite grows it to the largest image rendered).
DEFAULT_OFFSCREEN_SIZE = (64, 64)

#: Environment variable naming the cache directory.
CACHE_ENV_VAR = "CAMVLA_CACHE_DIR"

#: Suffix of the name of a mesh asset cloned for the visual geoms of a mesh shared with collision geoms.
CLONE_SUFFIX = "_camvla_fast"

# The decimation parameters below all enter the cache key (see _cache_name); none depends on a
# mesh's scale, so one cache file serves every scale the mesh is used at.
# Quadric decimation aggressiveness of fast_simplification (its default).
_AGG = 7.0
# At most this many decimation passes (see _quadric).
_MAX_PASSES = 4
# Vertices closer than this fraction of the bounding-box diagonal are welded before decimation.
_WELD_TOL = 1e-6
# Grid (in bbox diagonals) of the vertex clustering tried when plain quadric decimation fails.
_CLUSTER_TOL = 1.2e-2
# A candidate decimation is accepted when its surface deviation (99th percentile, see _SurfaceError)
# is within this fraction of the mesh's bounding-box diagonal.
_MAX_SURFACE_ERROR = 0.02
# Surface samples used to measure that deviation.
_ERR_SPARSE = 8_000
_ERR_DENSE = 40_000
# Shading normals are averaged over faces within this angle of each other (see _corner_normals).
_CREASE_DEG = 50.0
# A decimation that keeps more than this fraction of the faces is not worth a separate mesh.
_MAX_KEEP_RATIO = 0.8
# No decimated mesh goes below this many faces.
_MIN_FACES_EVER = 40
# The budget's keep ratio is chosen on this geometric grid (ratio = 2 ** (-k / 8)), so that tasks
# sharing a robot but differing slightly in their other meshes land on the same cache files.
_RATIO_GRID_STEPS = 8
_SUPPORTED_SUFFIXES = (".obj", ".stl")


class NotWorthDecimating(ValueError):
    """No decimation of a mesh is both faithful enough and small enough; it is kept as is.

    Attributes:
        cached: the verdict came from the disk cache rather than from a decimation attempt.
    """

    def __init__(self, message: str, cached: bool = False):
        super().__init__(message)
        self.cached = cached


@dataclasses.dataclass
class FastRenderReport:
    """What :func:`apply_fast_rendering` changed.

    Attributes:
        meshes_decimated: mesh assets now drawn from a decimated file (clones included).
        meshes_failed: meshes whose decimation failed; they keep their original file.
        faces_before: triangles of all visual mesh instances before (a mesh drawn by two geoms
            counts twice, as it is rendered twice).
        faces_after: the same after decimation.
        cache_hits: meshes whose decimation (or verdict that none is good enough) was found in the
            disk cache.
        cache_misses: meshes decimated (and written to the cache) by this call.
        materials_unreflected: plane/box materials whose reflectance was set to 0.
        cache_dir: the cache directory used.
        skipped: mesh name -> why it was kept as is (small, textured, format, ...).
    """

    meshes_decimated: int = 0
    meshes_failed: int = 0
    faces_before: int = 0
    faces_after: int = 0
    cache_hits: int = 0
    cache_misses: int = 0
    materials_unreflected: int = 0
    cache_dir: str = ""
    skipped: dict[str, str] = dataclasses.field(default_factory=dict)


def default_cache_dir() -> Path:
    """The mesh cache directory: ``$CAMVLA_CACHE_DIR`` or ``~/.cache/camvla_suite/meshes``."""
    env = os.environ.get(CACHE_ENV_VAR)
    if env:
        return Path(env).expanduser()
    return Path("~/.cache/camvla_suite/meshes").expanduser()


def apply_fast_rendering(
    model: Any,
    *,
    target_faces: int = DEFAULT_TARGET_FACES,
    min_faces: int = DEFAULT_MIN_FACES,
    floor_faces: int = DEFAULT_FLOOR_FACES,
    cache_dir: str | os.PathLike[str] | None = None,
    multisample: bool = True,
    offscreen_size: tuple[int, int] | None = DEFAULT_OFFSCREEN_SIZE,
) -> FastRenderReport:
    """Edit a robosuite task model in place for fast offscreen rendering; call before compiling it.

    Args:
        model: a merged robosuite model (``robosuite.models.tasks.ManipulationTask`` or any
            ``MujocoXML`` with ``.root`` and ``.asset``) whose mesh assets have absolute ``file``
            paths, as robosuite leaves them.
        target_faces: approximate triangle budget of all visual mesh instances in the scene. It
            sets each mesh's share (one keep ratio, from a fixed geometric grid, for all meshes);
            a mesh then gets between a quarter and eight times its share: the fewest faces that
            keep its surface within 2% of its size (see ``_decimate``). Fidelity wins over the
            budget, so detailed robots land above it (Lift/Panda: ~22k).
        min_faces: meshes with fewer triangles are kept as they are.
        floor_faces: a mesh's share is at least this many triangles.
        cache_dir: where decimated meshes are stored; ``$CAMVLA_CACHE_DIR`` or
            ``~/.cache/camvla_suite/meshes`` when None.
        multisample: keep MuJoCo's 4x multisampled offscreen buffer. False sets
            ``offsamples="0"``, which roughly halves the remaining cost of a small frame on a
            software rasteriser at the price of aliased edges (a visible change).
        offscreen_size: ``(width, height)`` of MuJoCo's offscreen framebuffer (robosuite's default
            is 640x480). Every frame clears and resolves the whole buffer, ~1 ms at 640x480 here,
            whatever the image size; robosuite's renderer grows the buffer on demand to the
            largest image requested, so a small start gives bit-identical images. Note that a
            ``mujoco.Renderer`` on the compiled model refuses images larger than this. None keeps
            the model's setting.

    Returns:
        A :class:`FastRenderReport`. A mesh that cannot be decimated (or whose result MuJoCo
        rejects) keeps its original file and is counted in ``meshes_failed``; this never raises
        for a bad mesh.
    """
    cache = Path(cache_dir).expanduser() if cache_dir is not None else default_cache_dir()
    report = FastRenderReport(cache_dir=str(cache))
    root = model.root
    asset = model.asset
    scene = _Scene(root)

    report.materials_unreflected = _disable_reflections(scene, asset)
    if not multisample:
        _set_visual(root, "quality", offsamples="0")
    if offscreen_size is not None:
        width, height = (int(x) for x in offscreen_size)
        _set_visual(root, "global", offwidth=str(width), offheight=str(height))

    # robosuite's edit_model_xml() rewrites every asset path with a component named "robosuite" to
    # point into the installed package, which would send MuJoCo to a file that does not exist.
    robosuite_in_path = "robosuite" in cache.resolve().parts

    plans: list[_MeshPlan] = []
    fixed_faces = 0
    for mesh in asset.findall("mesh"):
        name = mesh.get("name")
        uses = scene.visual_uses.get(name, [])
        if not uses:
            continue
        plan = _MeshPlan(mesh=mesh, name=name, uses=uses, pinned=name in scene.pinned_meshes)
        reason = _inspect_mesh(plan, scene, asset)
        if reason is None and plan.faces < min_faces:
            reason = "small"
        if reason is None and robosuite_in_path:
            reason = "cache dir path contains a 'robosuite' component"
        report.faces_before += plan.faces * len(uses)
        if reason is not None:
            report.skipped[name] = reason
            fixed_faces += plan.faces * len(uses)
        else:
            plans.append(plan)
    if robosuite_in_path and plans:
        logger.warning("not decimating: robosuite would rewrite mesh paths under cache dir %s", cache)

    ratio = _choose_ratio([(p.faces, len(p.uses)) for p in plans], fixed_faces, target_faces, floor_faces)
    to_validate: list[_MeshPlan] = []
    for plan in plans:
        plan.target = _target_count(plan.faces, ratio, floor_faces)
        if plan.target > _MAX_KEEP_RATIO * plan.faces:
            report.skipped[plan.name] = "not worth decimating"
            report.faces_after += plan.faces * len(plan.uses)
            continue
        try:
            plan.out_path, hit, plan.out_faces = decimate_to_cache(plan.source, plan.target, cache)
        except NotWorthDecimating as exc:  # a quality verdict, not an error
            logger.debug("keeping mesh %r as is: %s", plan.name, exc)
            report.skipped[plan.name] = str(exc)
            report.cache_hits += exc.cached
            report.cache_misses += not exc.cached
            report.faces_after += plan.faces * len(plan.uses)
            continue
        except Exception as exc:  # a bad mesh must never break the env: keep the original
            logger.warning("decimating mesh %r (%s) failed, keeping the original: %s", plan.name, plan.source, exc)
            report.meshes_failed += 1
            report.faces_after += plan.faces * len(plan.uses)
            continue
        if hit:
            report.cache_hits += 1
        else:
            report.cache_misses += 1
        to_validate.append(plan)

    for plan in _validate(to_validate):
        if plan.out_path is None:  # MuJoCo rejected it
            report.meshes_failed += 1
            report.faces_after += plan.faces * len(plan.uses)
            continue
        _install(plan, asset)
        report.meshes_decimated += 1
        report.faces_after += plan.out_faces * len(plan.uses)
    report.faces_after += fixed_faces
    logger.info(
        "fast rendering: %d meshes decimated (%d cache hits, %d built, %d failed), visual faces %d -> %d",
        report.meshes_decimated,
        report.cache_hits,
        report.cache_misses,
        report.meshes_failed,
        report.faces_before,
        report.faces_after,
    )
    return report


def decimate_to_cache(
    source: str | os.PathLike[str], target: int, cache_dir: str | os.PathLike[str]
) -> tuple[Path, bool, int]:
    """Decimate one mesh file to about ``target`` triangles through the disk cache.

    The cache file name hashes the source file's *content* with the decimation parameters and
    :data:`FORMAT_VERSION`, so an edited source mesh gets a new file. The file is written to a
    unique temporary name in the cache directory and renamed into place, so concurrent builders
    (env worker processes) never expose a partial file; the last rename wins with identical content.

    Args:
        source: an ``.obj`` or ``.stl`` file.
        target: wanted triangle count (quadric decimation may land slightly off it).
        cache_dir: the cache directory (created if missing).

    Returns:
        ``(path, cache_hit, n_faces)``: the decimated ``.obj`` and its triangle count.

    Raises:
        NotWorthDecimating: no decimation is faithful enough; this verdict is cached too (as a
            ``.keep`` file) so that later builds do not retry it.
        ValueError: the source mesh is degenerate.
        OSError: the source cannot be read or the cache cannot be written.
    """
    source = Path(source)
    data = source.read_bytes()
    path = Path(cache_dir) / _cache_name(source, data, target)
    keep = path.with_suffix(".keep")
    if path.exists():
        try:
            return path, True, _count_faces(path.suffix, path.read_bytes())
        except (OSError, ValueError):  # unreadable leftovers are rebuilt below
            logger.warning("cache file %s unreadable, rebuilding it", path)
    elif keep.exists():
        raise NotWorthDecimating(keep.read_text().strip() or "kept as is", cached=True)
    vertices, faces = _load_welded(source)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        vertices, faces = _decimate(vertices, faces, target)
    except NotWorthDecimating as exc:
        reason = f"{exc}\n"
        _atomic_write(keep, lambda fh: fh.write(reason))
        raise
    header = f"decimated by camvla_suite from {source.name}"
    _atomic_write(path, lambda fh: _write_obj(fh, vertices, faces, header))
    return path, False, len(faces)


# ----------------------------------------------------------------------------------------------
# Scene analysis


@dataclasses.dataclass
class _MeshPlan:
    mesh: ET.Element
    name: str
    uses: list[tuple[ET.Element, dict[str, str]]]  # visual-only geoms drawing it, resolved attributes
    pinned: bool  # also used by something that must keep the original (a collision geom, ...)
    source: Path | None = None
    faces: int = 0
    target: int = 0
    out_path: Path | None = None
    out_faces: int = 0
    shell: bool = False


class _Scene:
    """Geoms of a model with MuJoCo's default classes resolved, split into visual and other uses."""

    def __init__(self, root: ET.Element):
        self.root = root
        self._defaults: dict[str, tuple[str | None, dict[str, str]]] = {}
        for top in root.findall("default"):
            self._read_defaults(top, None)
        compiler: dict[str, str] = {}
        for elem in root.iter("compiler"):
            compiler.update(elem.attrib)
        lo, hi = (int(x) for x in compiler.get("inertiagrouprange", "0 5").split())
        self._inertia_groups = (lo, hi)
        self._inertia_from_geom = compiler.get("inertiafromgeom", "auto")

        self.geoms: list[tuple[ET.Element, dict[str, str]]] = []  # (geom, resolved attributes)
        self.visual_uses: dict[str, list[tuple[ET.Element, dict[str, str]]]] = {}
        self.pinned_meshes: set[str] = set()
        for world in root.findall("worldbody"):
            self._walk(world, body=None, childclass=None)
        # Anything else naming a mesh (a mesh-fitted primitive, a collision geom, a default, a
        # flex, ...) depends on the original geometry and keeps it.
        geom_ids = {id(g) for g, _ in self.geoms}
        for elem in root.iter():
            mesh = elem.get("mesh")
            if mesh is not None and id(elem) not in geom_ids and elem.tag != "mesh":
                self.pinned_meshes.add(mesh)

    def _read_defaults(self, elem: ET.Element, parent: str | None) -> None:
        name = elem.get("class", "main")
        attrs: dict[str, str] = {}
        for geom in elem.findall("geom"):
            attrs.update(geom.attrib)
        self._defaults[name] = (parent, attrs)
        for child in elem.findall("default"):
            self._read_defaults(child, name)

    def _resolve(self, geom: ET.Element, childclass: str | None) -> dict[str, str]:
        chain: list[dict[str, str]] = []
        cls: str | None = geom.get("class") or childclass or "main"
        while cls is not None and cls in self._defaults:
            parent, attrs = self._defaults[cls]
            chain.append(attrs)
            cls = parent
        resolved: dict[str, str] = {}
        for attrs in reversed(chain):
            resolved.update(attrs)
        resolved.update(geom.attrib)
        return resolved

    def _walk(self, elem: ET.Element, body: ET.Element | None, childclass: str | None) -> None:
        for child in elem:
            if child.tag == "geom":
                attrs = self._resolve(child, childclass)
                self.geoms.append((child, attrs))
                mesh = attrs.get("mesh")
                if mesh is None:
                    continue
                if self._is_visual_only(attrs, body):
                    self.visual_uses.setdefault(mesh, []).append((child, attrs))
                else:
                    self.pinned_meshes.add(mesh)
            elif child.tag in ("body", "frame"):
                sub_body = child if child.tag == "body" else body
                self._walk(child, sub_body, child.get("childclass", childclass))

    def _is_visual_only(self, attrs: dict[str, str], body: ET.Element | None) -> bool:
        if attrs.get("type", "sphere") != "mesh":
            return False  # a primitive fitted to a mesh changes size with the mesh
        if attrs.get("contype", "1").strip() != "0" or attrs.get("conaffinity", "1").strip() != "0":
            return False
        if body is None:
            return True  # world geoms carry no inertia
        group = int(attrs.get("group", "0"))
        lo, hi = self._inertia_groups
        if not lo <= group <= hi or self._inertia_from_geom == "false":
            return True
        # In the inertia group range: the geom counts unless its body has an explicit <inertial>
        # and the compiler is allowed to prefer it ("auto"; "true" always sums the geoms).
        return self._inertia_from_geom == "auto" and body.find("inertial") is not None

    def material_textured(self, material: str | None, asset: ET.Element) -> bool:
        if not material:
            return False
        for mat in asset.findall("material"):
            if mat.get("name") == material:
                # MuJoCo >= 3.2 may also attach textures through <layer> children.
                return bool(mat.get("texture")) or mat.find("layer") is not None
        return False


def _disable_reflections(scene: _Scene, asset: ET.Element) -> int:
    """Zero the reflectance of materials on planes and boxes, the geoms MuJoCo draws mirrors for."""
    names = {
        attrs.get("material")
        for _, attrs in scene.geoms
        if attrs.get("type", "sphere") in ("plane", "box") and attrs.get("material")
    }
    changed = 0
    for mat in asset.findall("material"):
        if mat.get("name") in names and float(mat.get("reflectance", "0")) != 0.0:
            mat.set("reflectance", "0")
            changed += 1
    return changed


def _set_visual(root: ET.Element, tag: str, **attrs: str) -> None:
    """Set attributes of ``<visual><tag>``, creating the elements if needed."""
    visual = root.find("visual")
    if visual is None:
        visual = ET.SubElement(root, "visual")
    elem = visual.find(tag)
    if elem is None:
        elem = ET.SubElement(visual, tag)
    for key, value in attrs.items():
        elem.set(key, value)


def _inspect_mesh(plan: _MeshPlan, scene: _Scene, asset: ET.Element) -> str | None:
    """Fill ``plan.source``/``plan.faces``; return why the mesh must be kept, or None."""
    file = plan.mesh.get("file")
    if not file:
        return "inline or no file"
    source = Path(file)
    if source.suffix.lower() not in _SUPPORTED_SUFFIXES:
        return f"unsupported format {source.suffix}"
    if not source.is_absolute():
        return "relative file path"
    try:
        data = source.read_bytes()
        plan.faces = _count_faces(source.suffix, data)
    except (OSError, ValueError) as exc:
        return f"unreadable: {exc}"
    plan.source = source
    # Decimation drops texture coordinates: fine for untextured materials, and MuJoCo generates
    # coordinates itself for meshes that have none, but explicit UVs of a textured mesh would be lost.
    if any(scene.material_textured(attrs.get("material"), asset) for _, attrs in plan.uses):
        if source.suffix.lower() == ".obj" and (b"\nvt " in data or data.startswith(b"vt ")):
            return "textured with UVs"
    return None


# ----------------------------------------------------------------------------------------------
# Face budget


def _target_count(faces: int, ratio: float, floor_faces: int) -> int:
    return min(faces, max(floor_faces, math.ceil(ratio * faces)))


def _choose_ratio(meshes: list[tuple[int, int]], fixed: int, target: int, floor_faces: int) -> float:
    """The largest grid keep ratio whose scene total (``fixed`` + decimated instances) fits ``target``."""
    ratio = 1.0
    for k in range(0, 8 * _RATIO_GRID_STEPS + 1):
        ratio = 2.0 ** (-k / _RATIO_GRID_STEPS)
        total = fixed + sum(_target_count(n, ratio, floor_faces) * inst for n, inst in meshes)
        if total <= target:
            break
    return ratio


# ----------------------------------------------------------------------------------------------
# Mesh files


def _cache_name(source: Path, data: bytes, target: int) -> str:
    digest = hashlib.sha256()
    params = f"v{FORMAT_VERSION}|{_AGG}|{_WELD_TOL}|{_CLUSTER_TOL}|{_MAX_SURFACE_ERROR}|{_CREASE_DEG}|{target}|"
    digest.update(params.encode())
    digest.update(source.suffix.lower().encode() + b"|")
    digest.update(data)
    stem = re.sub(r"[^A-Za-z0-9_.-]", "_", source.stem)[:40]
    return f"{stem}-{target}-{digest.hexdigest()[:24]}.obj"


def _count_faces(suffix: str, data: bytes) -> int:
    """Triangle count of an OBJ/STL file without parsing its vertices (cheap for cache hits)."""
    suffix = suffix.lower()
    if suffix == ".obj":
        # Exporters write either triangles or polygons throughout: if the first face line is a
        # triangle, count face lines (fast); otherwise fan every polygon (slow, rare).
        first = data.find(b"\nf ")
        first_line = data[first + 1 : data.find(b"\n", first + 1)] if first >= 0 else b""
        if len(first_line.split()) <= 4:
            faces = data.count(b"\nf ") + data.startswith(b"f ")
        else:
            faces = sum(
                max(len(m.group(1).split()) - 2, 0)  # polygons are fanned into triangles
                for m in re.finditer(rb"^f[ \t]+(.*)$", data, re.M)
            )
        if faces == 0:
            raise ValueError("OBJ without faces")
        return faces
    if suffix == ".stl":
        if len(data) >= 84:
            (count,) = struct.unpack_from("<I", data, 80)
            if 84 + 50 * count == len(data):
                return count
        count = len(re.findall(rb"\bfacet\s+normal\b", data))
        if count == 0:
            raise ValueError("STL without facets")
        return count
    raise ValueError(f"unsupported mesh format {suffix}")


def _load_welded(source: Path) -> tuple[np.ndarray, np.ndarray]:
    """Load a mesh as one triangle soup and weld vertices that share a position.

    OBJ files split vertices along UV and normal seams and STL files store three vertices per
    facet; decimating such a mesh without welding treats every seam as a border and shatters it.
    """
    import trimesh

    mesh = trimesh.load(str(source), process=False, force="mesh")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0 or not np.all(np.isfinite(vertices)):
        raise ValueError(f"{source}: no faces or non-finite vertices")
    return _weld(vertices, faces, _WELD_TOL)


def _weld(vertices: np.ndarray, faces: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices on a grid of ``tol`` times the bounding-box diagonal (vertex clustering)."""
    diag = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
    if diag <= 0.0:
        raise ValueError("all vertices coincide")
    keys = np.round(vertices / (diag * tol)).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return _clean(vertices[first], inverse.reshape(-1)[faces])


def _clean(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop degenerate and duplicate triangles and unused vertices."""
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    _, keep = np.unique(np.sort(faces, axis=1), axis=0, return_index=True)
    faces = faces[np.sort(keep)]
    used, remap = np.unique(faces, return_inverse=True)
    return vertices[used], remap.reshape(faces.shape)


def _quadric(
    vertices: np.ndarray, faces: np.ndarray, target: int, preserve_border: bool
) -> tuple[np.ndarray, np.ndarray]:
    import fast_simplification

    # One call stops after a fixed number of collapse rounds; meshes with many open borders stall
    # well above the target, and a few more passes get them closer.
    for _ in range(_MAX_PASSES):
        if len(faces) <= target * 1.1:
            break
        before = len(faces)
        vertices, faces = fast_simplification.simplify(
            vertices, faces, target_count=int(target), agg=_AGG, preserve_border=preserve_border
        )
        vertices, faces = _clean(np.asarray(vertices, np.float64), np.asarray(faces, np.int64))
        if len(faces) > 0.95 * before or len(faces) < 4:
            break
    return vertices, faces


def _surface_samples(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int) -> np.ndarray:
    """``count`` points uniformly distributed over the surface (seeded: builds are reproducible)."""
    rng = np.random.default_rng(seed)
    tri = vertices[faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.sum() > 0.0:
        raise ValueError("mesh without area")
    idx = rng.choice(len(faces), size=count, p=area / area.sum())
    r1 = np.sqrt(rng.random(count))[:, None]
    r2 = rng.random(count)[:, None]
    t = tri[idx]
    return t[:, 0] * (1 - r1) + t[:, 1] * (r1 * (1 - r2)) + t[:, 2] * (r1 * r2)


class _SurfaceError:
    """Symmetric surface deviation from a reference mesh (99th percentile, in bbox diagonals).

    Distances are measured between point samples, so a perfect copy scores about 0.005 (the sample
    spacing); what this catches are the quadric failure modes that matter on screen: an open tube
    collapsing to a line, thin parts vanishing, borders pulled away.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        from scipy.spatial import cKDTree

        self._diag = float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))
        self._sparse = _surface_samples(vertices, faces, _ERR_SPARSE, seed=1)
        self._dense_tree = cKDTree(_surface_samples(vertices, faces, _ERR_DENSE, seed=2))

    def __call__(self, vertices: np.ndarray, faces: np.ndarray) -> float:
        from scipy.spatial import cKDTree

        dense = cKDTree(_surface_samples(vertices, faces, _ERR_DENSE, seed=3))
        lost, _ = dense.query(self._sparse)  # reference surface missing from the decimated one
        added, _ = self._dense_tree.query(_surface_samples(vertices, faces, _ERR_SPARSE, seed=4))
        return float(max(np.percentile(lost, 99), np.percentile(added, 99))) / self._diag


def _decimate(vertices: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    """Decimate to the fewest faces near ``target`` that keep the surface faithful.

    ``target`` is the mesh's share of the scene budget. The face count is searched on the ladder
    ``target * 2**j`` (j = -2 ... 3): downwards while plain quadric decimation stays within
    :data:`_MAX_SURFACE_ERROR` (big smooth links need fewer faces than their share), upwards when
    it does not (small detailed parts need more).

    Plain quadric decimation is best on clean closed meshes, but open borders are free to slide
    (collapsing an edge along an open tube costs nothing), which ruins CAD exports full of cracks
    and open shells (robosuite's pedestal: 96 pieces, 15k border edges, its column collapses to a
    line); some closed CAD meshes stall half-way with a broken surface (IIWA link 6). Each upward
    step therefore also tries vertex clustering (which stitches cracks, moving vertices by < 1% of
    the diagonal) followed by border-preserving quadric.

    Raises:
        NotWorthDecimating: no candidate is within tolerance and small enough to be worth it.
    """
    n = len(faces)
    if n < 4:
        raise ValueError(f"mesh too small to decimate ({n} faces)")
    error = _SurfaceError(vertices, faces)
    best = math.inf

    def attempt(count: int, cluster: float) -> tuple[np.ndarray, np.ndarray] | None:
        nonlocal best
        if count > _MAX_KEEP_RATIO * n:
            return None
        v, f = _weld(vertices, faces, cluster) if cluster > 0 else (vertices, faces)
        v, f = _quadric(v, f, count, preserve_border=cluster > 0)
        if len(f) < 4 or len(f) > _MAX_KEEP_RATIO * n or not np.all(np.isfinite(v)):
            return None
        err = error(v, f)
        best = min(best, err)
        return (v, f) if err <= _MAX_SURFACE_ERROR else None

    found = attempt(target, 0.0)
    if found is not None:
        for j in (1, 2):  # walk down while it stays faithful
            lower = attempt(max(target >> j, _MIN_FACES_EVER), 0.0)
            if lower is None:
                break
            found = lower
        return found
    for j in range(0, 4):
        count = target << j
        if count > _MAX_KEEP_RATIO * n:
            break
        found = (attempt(count, 0.0) if j > 0 else None) or attempt(count, _CLUSTER_TOL)
        if found is not None:
            return found
    raise NotWorthDecimating(
        f"no decimation of {n} faces from {target} up is within {_MAX_SURFACE_ERROR:.3f} bbox diagonals "
        f"(best {best:.3f})"
    )


def _corner_normals(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Crease-aware shading normals: ``(normals, corner_index)`` with ``corner_index`` shaped like faces.

    Each face corner averages (area-weighted) the normals of the faces around its vertex that are
    within :data:`_CREASE_DEG` of its own face, so smooth surfaces shade smoothly and hard edges stay
    hard. Without explicit normals MuJoCo shades a decimated mesh visibly faceted.
    """
    tri = vertices[faces]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2 * area
    unit = cross / np.maximum(np.linalg.norm(cross, axis=1, keepdims=True), 1e-30)
    corner_vertex = faces.reshape(-1)
    corner_face = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(corner_vertex, kind="stable")
    counts = np.bincount(corner_vertex, minlength=len(vertices))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    degree = int(counts.max())
    # ring[v, k]: k-th face around vertex v (-1 padding), so the averaging is one batched product.
    rank = np.arange(len(order)) - np.repeat(starts, counts)
    ring = np.full((len(vertices), degree), -1, dtype=np.int64)
    ring[corner_vertex[order], rank] = corner_face[order]
    own = unit[corner_face]
    cos_crease = math.cos(math.radians(_CREASE_DEG))
    normals = np.zeros_like(own)
    for k in range(degree):  # a loop over ring slots keeps memory linear even at high-degree vertices
        other = ring[corner_vertex, k]
        valid = other >= 0
        take = valid & (np.einsum("cj,cj->c", own, unit[other]) >= cos_crease)
        normals += np.where(take[:, None], cross[other], 0.0)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    normals = np.round(normals, 6)
    unique, index = np.unique(normals, axis=0, return_inverse=True)
    return unique, index.reshape(faces.shape)


def _write_obj(fh: IO[str], vertices: np.ndarray, faces: np.ndarray, header: str) -> None:
    normals, corner = _corner_normals(vertices, faces)
    fh.write(f"# {header}\n")
    np.savetxt(fh, vertices, fmt="v %.9g %.9g %.9g")
    np.savetxt(fh, normals, fmt="vn %.6g %.6g %.6g")
    refs = np.stack([faces + 1, corner + 1], axis=-1).reshape(len(faces), 6)
    np.savetxt(fh, refs, fmt="f %d//%d %d//%d %d//%d")


def _atomic_write(path: Path, write: Callable[[IO[str]], object]) -> None:
    """Write a file through a unique temporary file next to ``path``, then rename it into place.

    ``os.replace`` is atomic on POSIX, so readers (other env processes) see either no file or a
    complete one, and concurrent writers of the same key simply replace each other's identical file.
    """
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; the cache may be shared
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# ----------------------------------------------------------------------------------------------
# Validation and installation


def _validation_xml(plans: list[_MeshPlan]) -> str:
    root = ET.Element("mujoco")
    # Only the meshes are compiled: an empty world keeps this to a few milliseconds.
    asset = ET.SubElement(root, "asset")
    body = ET.SubElement(ET.SubElement(root, "worldbody"), "body")
    for i, plan in enumerate(plans):
        attrs = dict(plan.mesh.attrib)
        attrs.update(name=f"m{i}", file=str(plan.out_path))
        if plan.shell:
            attrs["inertia"] = "shell"
        ET.SubElement(asset, "mesh", attrs)
        ET.SubElement(body, "geom", type="mesh", mesh=f"m{i}", contype="0", conaffinity="0", group="3")
    ET.SubElement(body, "inertial", pos="0 0 0", mass="1", diaginertia="1 1 1")
    return ET.tostring(root, encoding="unicode")


def _compiles(plans: list[_MeshPlan]) -> tuple[bool, str]:
    import mujoco

    try:
        mujoco.MjModel.from_xml_string(_validation_xml(plans))
    except Exception as exc:
        return False, str(exc).strip().splitlines()[0]
    return True, ""


def _validate(plans: list[_MeshPlan]) -> Iterator[_MeshPlan]:
    """Yield the plans with ``out_path`` cleared where MuJoCo rejects the decimated mesh.

    MuJoCo computes a volume for every mesh and refuses meshes whose volume is too small, even when
    no geom takes inertia from them. Such a mesh is retried with ``inertia="shell"`` (area-based):
    harmless here because the geoms drawing it do not contribute to inertia.
    """
    if not plans:
        return
    ok, _ = _compiles(plans)
    for plan in plans:
        if not ok:
            good, err = _compiles([plan])
            if not good and plan.mesh.get("inertia") not in ("shell",):
                plan.shell = True
                good, _ = _compiles([plan])
            if not good:
                logger.warning(
                    "MuJoCo rejects decimated mesh %r (%s), keeping the original: %s",
                    plan.name,
                    plan.out_path,
                    err,
                )
                plan.out_path = None
        yield plan


def _install(plan: _MeshPlan, asset: ET.Element) -> None:
    """Point the mesh (or, for a shared mesh, a clone used by the visual geoms) at the decimated file."""
    target = plan.mesh
    if plan.pinned:
        target = ET.Element("mesh", dict(plan.mesh.attrib))
        clone_name = plan.name + CLONE_SUFFIX
        target.set("name", clone_name)
        children = list(asset)
        asset.insert(children.index(plan.mesh) + 1, target)
        for geom, _ in plan.uses:
            geom.set("mesh", clone_name)
    target.set("file", str(plan.out_path))
    if plan.shell:
        target.set("inertia", "shell")
