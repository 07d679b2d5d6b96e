"""Field boundaries from files: GeoJSON, KML, GML, WKT, GeoPackage and shapefile.

Every reader returns :class:`Feature` objects (a shapely geometry in the file's coordinates,
its properties, a label); :func:`read_boundary` picks one, checks it is a valid polygon and
brings it to WGS84 lon/lat (or keeps it planar with ``crs="planar"``).

Coordinates are lon/lat (WGS84, as RFC 7946 says for GeoJSON) unless the file names another CRS
(a shapefile's ``.prj``, a GeoPackage's ``srs_id``, a legacy GeoJSON ``crs`` member, a GML
``srsName``) or the caller passes ``crs=``. GML files are read as lon,lat pairs whatever the
``srsName``'s official axis order (the Fields2Cover parcel is written that way).

Files are untrusted input: a file that cannot be read as a boundary is refused with a
``ValueError`` naming the file and the problem, never another exception. The limits and the
checks of :mod:`agri_gym.geo.untrusted` come first (file size, ring size, nesting, finite
coordinates); KML and GML are parsed with ``defusedxml`` (a DTD, an entity declaration or an
external reference is refused); a GeoPackage is opened read-only and immutable, its SQL bounded
in steps (:data:`GPKG_STEPS_K`) and rows (:data:`MAX_FEATURES`), its WKB walked before GEOS
reads it; a shapefile's files are read as bounded bytes for pyshp.
"""

from __future__ import annotations

import codecs
import contextlib
import io
import json
import re
import sqlite3
import struct
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.request import pathname2url

import numpy as np

from agri_gym.geo.georef import LONLAT, PLANAR, check_lonlat, transformer
from agri_gym.geo.untrusted import (
    as_array,
    check_wkb,
    check_wkt,
    file_size,
    geojson_geometry,
    polygon_of,
    read_bytes,
    read_text,
    short_repr,
    tokens,
)

__all__ = [
    "GPKG_STEPS_K",
    "MAX_FEATURES",
    "SUFFIXES",
    "Feature",
    "pick_feature",
    "read_boundary",
    "read_features",
]

SUFFIXES = {
    ".geojson": "geojson",
    ".json": "geojson",
    ".kml": "kml",
    ".gml": "gml",
    ".xml": "gml",
    ".wkt": "wkt",
    ".gpkg": "gpkg",
    ".shp": "shapefile",
}
#: The most rows read from a GeoPackage (a view may make rows without end).
MAX_FEATURES = 100_000
#: SQLite virtual-machine steps allowed for reading a GeoPackage (in thousands).
GPKG_STEPS_K = 20_000


@dataclass(frozen=True)
class Feature:
    """One geometry read from a file, in the file's coordinates.

    Attributes:
        geometry: a shapely geometry.
        properties: the feature's attributes (GeoJSON properties, KML name, table columns).
        crs: the CRS of the coordinates (``"EPSG:4326"`` for lon/lat), or ``"planar"``.
        notes: what the reader repaired or noticed (an unclosed ring), quoted in errors.
    """

    geometry: Any
    properties: dict[str, Any] = field(default_factory=dict)
    crs: str = LONLAT
    notes: tuple[str, ...] = ()

    def describe(self, index: int) -> str:
        """A one-line summary for the 'several features' error."""
        props = ", ".join(f"{k}={short_repr(v)}" for k, v in list(self.properties.items())[:3])
        kind = self.geometry.geom_type if self.geometry is not None else "no geometry"
        return f"  feature={index}: {kind}" + (f" ({props})" if props else "")


# ------------------------------------------------------------------------------ GeoJSON
def _geojson_crs(obj: Mapping[str, Any]) -> str:
    """The legacy (pre RFC 7946) ``crs`` member, if any; lon/lat otherwise."""
    crs = obj.get("crs")
    props = crs.get("properties") if isinstance(crs, Mapping) else None
    name = props.get("name", "") if isinstance(props, Mapping) else ""
    if not isinstance(name, str) or not name:
        return LONLAT
    if name.upper().endswith(("CRS84", "EPSG::4326", "EPSG:4326")):
        return LONLAT
    match = re.search(r"EPSG:+(\d+)", name, re.IGNORECASE)
    return f"EPSG:{match.group(1)}" if match else name


def _read_geojson(path: Path) -> list[Feature]:
    text = read_text(path, "GeoJSON file")
    try:
        obj = json.loads(text)
    except RecursionError:
        raise ValueError(f"{path.name}: JSON nested too deep") from None
    except ValueError as exc:  # JSONDecodeError, and an integer of over 4,300 digits
        raise ValueError(f"cannot read GeoJSON {path.name}: {exc}") from None
    if not isinstance(obj, Mapping):
        raise ValueError(f"{path.name}: not a GeoJSON object")
    crs = _geojson_crs(obj)
    kind = obj.get("type")
    if kind == "FeatureCollection":
        raw = as_array(obj.get("features") or [], path.name, "'features'")
    elif kind == "Feature":
        raw = [obj]
    else:
        raw = [{"type": "Feature", "geometry": obj, "properties": {}}]
    out = []
    for k, feat in enumerate(raw):
        notes: list[str] = []
        if not isinstance(feat, Mapping):
            raise ValueError(f"{path.name}: feature {k} is not a GeoJSON Feature")
        geom = feat.get("geometry")
        shp = None if geom is None else geojson_geometry(geom, f"feature {k}", notes)
        props = feat.get("properties")
        out.append(
            Feature(shp, dict(props) if isinstance(props, Mapping) else {}, crs, tuple(notes))
        )
    return out


# ------------------------------------------------------------------------ KML / GML
def _local(tag: Any) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _find(elem: ET.Element, name: str) -> list[ET.Element]:
    return [e for e in elem.iter() if _local(e.tag) == name]


def _coords_text(text: str | None, where: str) -> list[tuple[float, ...]]:
    toks = tokens(text or "", where)
    try:
        return [tuple(float(v) for v in tok.split(",")) for tok in toks]
    except ValueError as exc:
        raise ValueError(f"{where}: malformed coordinates ({exc})") from None


def _pos_list(text: str | None, where: str) -> list[tuple[float, float]]:
    toks = tokens(text or "", where, per_position=2)
    try:
        vals = [float(v) for v in toks]
    except ValueError as exc:
        raise ValueError(f"{where}: malformed posList ({exc})") from None
    if len(vals) % 2:
        raise ValueError(f"{where}: a posList of {len(vals)} values, not x y pairs")
    return list(zip(vals[0::2], vals[1::2], strict=True))


def _xml_polygon(poly: ET.Element, where: str, notes: list[str]) -> Any:
    def ring_of(boundary: ET.Element) -> Sequence[tuple[float, ...]]:
        coords = _find(boundary, "coordinates")
        if coords:
            return _coords_text(coords[0].text, where)
        pos = _find(boundary, "posList")  # GML 3: "x y x y ..."
        if pos:
            return _pos_list(pos[0].text, where)
        return []

    outer = [e for e in poly if _local(e.tag) in ("outerBoundaryIs", "exterior")]
    inner = [e for e in poly if _local(e.tag) in ("innerBoundaryIs", "interior")]
    if not outer:
        raise ValueError(f"{where}: a Polygon without an outer boundary")
    return polygon_of([ring_of(outer[0])] + [ring_of(e) for e in inner], where, notes)


def _parse_xml(path: Path) -> ET.Element:
    # defusedxml is the geo extra: the XML readers refuse DTDs, entities, external references
    import defusedxml
    import defusedxml.ElementTree as DET

    data = read_bytes(path, "XML file")
    try:
        return DET.fromstring(data, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except defusedxml.DTDForbidden:
        why = "a DTD (<!DOCTYPE ...>: where entity expansion and external entities live)"
    except defusedxml.EntitiesForbidden:
        why = "an entity declaration (<!ENTITY ...>: entity expansion)"
    except defusedxml.ExternalReferenceForbidden:
        why = "an external reference"
    except (ET.ParseError, ValueError, LookupError) as exc:  # LookupError: unknown encoding
        raise ValueError(f"cannot read {path.name}: malformed XML: {exc}") from None
    raise ValueError(f"{path.name}: refused: the XML holds {why}, never read from a boundary file")


def _read_kml(path: Path) -> list[Feature]:
    from shapely.geometry import MultiPolygon

    root = _parse_xml(path)
    out = []
    for k, mark in enumerate(_find(root, "Placemark")):
        notes: list[str] = []
        names = [e for e in mark if _local(e.tag) == "name"]
        props = {"name": (names[0].text or "").strip()} if names else {}
        polys = [
            _xml_polygon(p, f"placemark {k} polygon {j}", notes)
            for j, p in enumerate(_find(mark, "Polygon"))
        ]
        if not polys:
            other = _find(mark, "LineString") or _find(mark, "Point")
            kind = _local(other[0].tag) if other else "no geometry"
            out.append(Feature(_Named(kind), props, LONLAT, ()))
            continue
        geom = polys[0] if len(polys) == 1 else MultiPolygon(polys)
        out.append(Feature(geom, props, LONLAT, tuple(notes)))
    return out


@dataclass(frozen=True)
class _Named:
    """A geometry we don't read further (a KML LineString): only its type, for the error."""

    geom_type: str
    is_empty: bool = False


def _read_gml(path: Path) -> list[Feature]:
    root = _parse_xml(path)
    parents = {child: elem for elem in root.iter() for child in elem}
    out = []
    for k, poly in enumerate(_find(root, "Polygon")):
        notes: list[str] = []
        geom = _xml_polygon(poly, f"polygon {k}", notes)
        srs = poly.get("srsName", "")
        # EPSG:4258 (ETRS89) is within a metre of WGS84 in Europe; other CRSs are projected
        crs = LONLAT if srs in ("", "EPSG:4326", "EPSG:4258") or "CRS84" in srs else srs
        # the nearest ancestor with an id names the polygon (the parcel's <Field id="boundary">)
        node: ET.Element | None = parents.get(poly)
        while node is not None and node.get("id") is None:
            node = parents.get(node)
        props = {"element": _local(node.tag), "id": node.get("id")} if node is not None else {}
        out.append(Feature(geom, props, crs, tuple(notes)))
    return out


# ----------------------------------------------------------------- WKT, GPKG, shapefile
def _read_wkt(path: Path) -> list[Feature]:
    import shapely

    lines = [ln.strip() for ln in read_text(path, "WKT file").splitlines() if ln.strip()]
    out = []
    for k, line in enumerate(lines):
        where = f"{path.name} line {k + 1}"
        check_wkt(line, where)
        try:
            geom = shapely.from_wkt(line)
        except Exception as exc:  # shapely's GEOSException
            raise ValueError(f"{where}: malformed WKT: {exc}") from None
        out.append(Feature(geom, {"line": k + 1}, LONLAT, ()))
    return out


def gpkg_blob_to_wkb(blob: bytes) -> bytes:
    """The WKB inside a GeoPackage geometry blob (GeoPackage 1.x, section 2.1.3)."""
    if len(blob) < 8 or blob[:2] != b"GP":
        raise ValueError("not a GeoPackage geometry blob (no 'GP' magic)")
    flags = blob[3]
    envelope = (flags >> 1) & 0x07
    sizes = {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}
    if envelope not in sizes:
        raise ValueError(f"bad GeoPackage envelope code {envelope}")
    return blob[8 + sizes[envelope] :]


def gpkg_blob_srs(blob: bytes) -> int:
    """The srs_id in a GeoPackage geometry blob header."""
    if len(blob) < 8:
        raise ValueError("not a GeoPackage geometry blob (under 8 bytes)")
    order = "<" if blob[3] & 0x01 else ">"
    return int(struct.unpack(order + "i", blob[4:8])[0])


def _quote(name: Any) -> str:
    """An SQL identifier, quoted (a table name read from the file itself)."""
    return '"' + str(name).replace('"', '""') + '"'


def _read_gpkg(path: Path) -> list[Feature]:
    size = file_size(path, "GeoPackage")
    # read-only and immutable: no journal, no lock file beside it, nothing written
    uri = f"file:{pathname2url(str(path.resolve()))}?mode=ro&immutable=1"
    try:
        con = sqlite3.connect(uri, uri=True)
    except sqlite3.Error as exc:
        raise ValueError(f"cannot open GeoPackage {path.name}: {exc}") from None
    steps = [0]

    def budget() -> int:  # a view may compute without end: stop after GPKG_STEPS_K steps
        steps[0] += 1
        return int(steps[0] > GPKG_STEPS_K)

    con.set_progress_handler(budget, 1000)
    if hasattr(con, "setlimit"):  # Python 3.11+: no string or blob longer than the file
        con.setlimit(sqlite3.SQLITE_LIMIT_LENGTH, max(size, 1_000_000))
    try:
        return _gpkg_rows(con, path)
    except sqlite3.Error as exc:
        why = "too much work (a looping view?)" if steps[0] > GPKG_STEPS_K else str(exc)
        hint = " (not a GeoPackage?)" if "no such table" in why else ""
        raise ValueError(f"cannot read GeoPackage {path.name}: {why}{hint}") from None
    except UnicodeDecodeError as exc:  # a text column that is not UTF-8 (the deep fuzz run's)
        raise ValueError(
            f"cannot read GeoPackage {path.name}: a text value is not UTF-8 ({exc})"
        ) from None
    finally:
        con.close()


def _gpkg_rows(con: sqlite3.Connection, path: Path) -> list[Feature]:
    import shapely

    layers = con.execute(
        "SELECT table_name, column_name, srs_id FROM gpkg_geometry_columns"
    ).fetchmany(1000)
    srs = {}
    for srs_id, org, code in con.execute(
        "SELECT srs_id, organization, organization_coordsys_id FROM gpkg_spatial_ref_sys"
    ).fetchmany(10_000):
        srs[str(srs_id)] = f"{str(org).upper()}:{code}"
    out: list[Feature] = []
    for table, column, srs_id in layers:
        cur = con.execute(f"SELECT * FROM {_quote(table)}")
        names = [d[0] for d in cur.description]
        if column not in names:
            raise ValueError(f"{path.name}: layer {table!r} has no geometry column {column!r}")
        code = srs.get(str(srs_id), f"EPSG:{srs_id}")
        crs = LONLAT if code in ("EPSG:4326", "OGC:CRS84") else code
        for row in cur:
            if len(out) >= MAX_FEATURES:
                raise ValueError(f"{path.name}: over {MAX_FEATURES:,} rows")
            rec = dict(zip(names, row, strict=True))
            blob = rec.pop(column)
            props = {"layer": table, **{k: v for k, v in rec.items() if k != "fid"}}
            if blob is None:
                out.append(Feature(None, props))
                continue
            where = f"{path.name} layer {table!r} row {len(out)}"
            if not isinstance(blob, bytes):
                raise ValueError(f"{where}: the geometry is not a blob")
            wkb = gpkg_blob_to_wkb(blob)
            check_wkb(wkb, where)
            try:
                geom = shapely.from_wkb(wkb)
            except Exception as exc:  # shapely's GEOSException
                raise ValueError(f"{where}: malformed WKB: {exc}") from None
            out.append(Feature(geom, props, crs))
    return out


def _prj_crs(path: Path) -> str:
    # pyproj is the geo extra (and slow to load): imported where a .prj is read
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        parsed = CRS.from_wkt(read_text(path, "projection file"))
    except CRSError as exc:
        raise ValueError(f"{path.name}: not a CRS: {exc}") from None
    return LONLAT if parsed.is_geographic else str(parsed.to_string())


def _read_shapefile(path: Path) -> list[Feature]:
    import shapefile  # pyshp

    crs = _prj_crs(path.with_suffix(".prj")) if path.with_suffix(".prj").is_file() else LONLAT
    parts = {"shp": io.BytesIO(read_bytes(path, "shapefile"))}
    for ext in ("shx", "dbf"):
        side = path.with_suffix(f".{ext}")
        if side.is_file():
            parts[ext] = io.BytesIO(read_bytes(side, f".{ext} file"))
    encoding = "utf-8"
    cpg = path.with_suffix(".cpg")
    if cpg.is_file():
        name = read_bytes(cpg, ".cpg file")[:64].decode("ascii", "replace").strip()
        with contextlib.suppress(LookupError):  # an unknown code page: UTF-8
            encoding = codecs.lookup(name).name
    try:
        # pyshp reads bytes of the file: any of its exceptions is a malformed file
        reader = shapefile.Reader(encoding=encoding, encodingErrors="replace", **parts)
        with reader:
            names = [f[0] for f in reader.fields[1:]] if "dbf" in parts else []
            shapes = (
                [(r.shape, list(r.record)) for r in reader.iterShapeRecords()]
                if "dbf" in parts
                else [(s, []) for s in reader.iterShapes()]
            )
    except Exception as exc:  # struct.error, ShapefileException, IndexError, ...
        raise ValueError(
            f"cannot read shapefile {path.name}: {type(exc).__name__}: {exc}"
        ) from None
    out = []
    for k, (shape, record) in enumerate(shapes):
        props = dict(zip(names, record, strict=False))
        try:
            gi = shape.__geo_interface__
        except Exception as exc:  # pyshp's own checks of a shape's parts
            raise ValueError(f"{path.name} shape {k}: {type(exc).__name__}: {exc}") from None
        geom = geojson_geometry(gi, f"{path.name} shape {k}") if gi.get("coordinates") else None
        out.append(Feature(geom, props, crs))
    return out


_READERS = {
    "geojson": _read_geojson,
    "kml": _read_kml,
    "gml": _read_gml,
    "wkt": _read_wkt,
    "gpkg": _read_gpkg,
    "shapefile": _read_shapefile,
}


def read_features(path: str | Path) -> list[Feature]:
    """Every feature of a boundary file, format by suffix (see :data:`SUFFIXES`).

    Raises:
        TypeError: ``path`` is not a path.
        ValueError: an unknown suffix, no such file, a file that cannot be read as a boundary
            (the message names the file and the problem), a file over the limits of the
            module docstring, no features.
    """
    if not isinstance(path, (str, Path)):
        raise TypeError(f"path must be a str or Path, got {type(path).__name__}")
    path = Path(path)
    fmt = SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(
            f"unknown boundary file type {path.suffix!r} ({path.name}); use one of "
            f"{', '.join(sorted(SUFFIXES))}"
        )
    if not path.is_file():
        raise ValueError(f"no such boundary file: {path}")
    feats = _READERS[fmt](path)
    if not feats:
        raise ValueError(f"{path}: no features (no geometry found)")
    return feats


# ------------------------------------------------------------------------------ picking
def pick_feature(
    feats: Sequence[Feature], feature: int | Mapping[str, Any] | None, source: str = ""
) -> tuple[int, Feature]:
    """The one feature asked for: by index, by ``{"property": value}``, or the only one."""
    where = f"{source}: " if source else ""
    listing = "\n".join(f.describe(k) for k, f in enumerate(feats[:20]))
    if len(feats) > 20:
        listing += f"\n  ... and {len(feats) - 20:,} more"
    if feature is None:
        if len(feats) == 1:
            return 0, feats[0]
        raise ValueError(
            f"{where}{len(feats)} features and none picked; pass feature=INDEX or "
            f'feature={{"property": value}}:\n{listing}'
        )
    if isinstance(feature, Mapping):
        if not all(isinstance(key, str) for key in feature):
            raise ValueError(
                f"feature={{property: value}} needs string properties, got {short_repr(feature)}"
            )
        hits = [
            k
            for k, f in enumerate(feats)
            if all(f.properties.get(key) == val for key, val in feature.items())
        ]
        if len(hits) != 1:
            what = "no feature" if not hits else f"{len(hits)} features"
            raise ValueError(f"{where}{what} match {short_repr(dict(feature))}:\n{listing}")
        return hits[0], feats[hits[0]]
    if isinstance(feature, bool) or not isinstance(feature, (int, np.integer)):
        raise ValueError(
            f"feature must be an index or a {{property: value}} dict, got {short_repr(feature)}"
        )
    if not 0 <= int(feature) < len(feats):
        raise ValueError(
            f"{where}feature={short_repr(feature)} out of range, {len(feats)} features:\n{listing}"
        )
    return int(feature), feats[int(feature)]


def check_polygon(geom: Any, what: str, notes: Sequence[str] = ()) -> Any:
    """The geometry if it is a valid, non-empty (Multi)Polygon; a ``ValueError`` naming why not.

    Raises:
        TypeError: ``geom`` is not a shapely geometry (nor None).
        ValueError: not a (Multi)Polygon, empty, a coordinate that is not finite, invalid.
    """
    import shapely
    from shapely.validation import explain_validity

    if geom is not None and not isinstance(getattr(geom, "geom_type", None), str):
        raise TypeError(f"{what} must be a shapely geometry, got {type(geom).__name__}")
    if geom is None or geom.geom_type not in ("Polygon", "MultiPolygon"):
        kind = "no geometry" if geom is None else f"a {geom.geom_type}"
        raise ValueError(f"{what} is {kind}, not a Polygon or MultiPolygon")
    if not isinstance(geom, shapely.Geometry):
        raise TypeError(f"{what} must be a shapely geometry, got {type(geom).__name__}")
    if geom.is_empty:
        raise ValueError(f"{what} is an empty polygon (zero area)")
    xy = shapely.get_coordinates(geom)
    if not np.isfinite(xy).all():
        bad = xy[~np.isfinite(xy).all(axis=1)][0]
        raise ValueError(f"{what} has a position that is not finite: {bad.tolist()}")
    if geom.area <= 0:
        raise ValueError(f"{what} is an empty polygon (zero area)")
    if not geom.is_valid:
        why = explain_validity(geom)
        extra = ("; " + "; ".join(notes)) if notes else ""
        raise ValueError(f"{what} is not a valid polygon: {why}{extra}")
    return geom


def _to_lonlat(geom: Any, crs: str) -> Any:
    import shapely

    tr = transformer(crs, LONLAT)

    def fn(xy: np.ndarray) -> np.ndarray:
        lon, lat = tr.transform(xy[:, 0], xy[:, 1])
        return np.stack([lon, lat], axis=1)

    return shapely.transform(geom, fn)


def read_boundary(
    path: str | Path,
    *,
    feature: int | Mapping[str, Any] | None = None,
    crs: str | None = None,
) -> tuple[Any, str]:
    """The picked polygon in WGS84 lon/lat (or planar) and the CRS it is in.

    Args:
        path: the boundary file (see :func:`read_features`).
        feature: which feature of a file with several: an index or ``{"property": value}``.
        crs: override the file's CRS: ``"planar"`` keeps the coordinates as local metres,
            ``"EPSG:xxxx"`` (any CRS pyproj knows) reads them in that CRS and converts them to
            lon/lat.

    Raises:
        ValueError: what :func:`read_features` raises, a feature that is not a valid polygon,
            an unknown CRS, lon/lat out of range.
    """
    import shapely

    if crs is not None and not isinstance(crs, str):
        raise ValueError(f"crs must be a CRS string ('EPSG:xxxx' or 'planar'), got {crs!r}")
    feats = read_features(path)
    index, feat = pick_feature(feats, feature, str(path))
    what = f"{Path(path).name} feature {index}"
    geom = check_polygon(feat.geometry, what, feat.notes)
    geom = shapely.force_2d(geom)
    src = crs or feat.crs
    if src == PLANAR:
        return geom, PLANAR
    if src != LONLAT:
        geom = _to_lonlat(geom, src)
    coords = shapely.get_coordinates(geom)
    check_lonlat(coords[:, 0], coords[:, 1], what)
    return check_polygon(geom, what, feat.notes), LONLAT
