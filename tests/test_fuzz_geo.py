"""Untrusted boundary files: fuzzed readers, options and the limits (issue 25).

The contract, for ``read_features``, ``read_boundary``, ``read_field`` and
``field_from_polygon`` and every option: bad input is a ``ValueError`` or ``TypeError`` that
agri_gym itself raises (a message written for the user, never a library's exception passing
through), never another exception, a hang or a crash; valid input gives a Field.

Files are mutated GeoJSON, KML, GML, WKT, GeoPackage and shapefile bytes (truncated,
bit-flipped, spliced; NaN, infinite and huge coordinates; empty, unclosed and self-intersecting
rings; wrong nesting, wrong CRS, deep nesting). Two profiles, both with fixed seeds
(``derandomize``): the quick one here (``AGRISPRAY_FUZZ_QUICK`` examples per entry point,
default 200); the deep one with ``-m slow`` (``AGRISPRAY_FUZZ_EXAMPLES``, default 10,000).
``python tests/test_fuzz_geo.py -atheris_runs=N`` runs atheris (coverage-guided) on the file
readers, where it is installed. A watchdog (:func:`fuzz_tally.watchdog`: 60 s of CPU time,
600 s of wall-clock time) fails an example that runs past it: that is a hang, not a speed goal.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import resource
import sqlite3
import struct
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

shapely = pytest.importorskip("shapely")
pytest.importorskip("pyproj")
pytest.importorskip("defusedxml")
shapefile = pytest.importorskip("shapefile")

from conftest import shared_data  # noqa: E402
from fuzz_tally import Tally, tallied, watchdog  # noqa: E402
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.control import currently_in_test_context  # noqa: E402

from agri_gym import Field  # noqa: E402
from agri_gym.geo import field_from_polygon, read_boundary, read_features, read_field  # noqa: E402
from agri_gym.geo.grid import MAX_CELLS, build_grid  # noqa: E402
from agri_gym.geo.read import Feature  # noqa: E402
from agri_gym.geo.untrusted import MAX_FILE_BYTES, MAX_NESTING, MAX_RING_VERTICES  # noqa: E402
from agri_gym.geo.validate import check_plan, validate_plan  # noqa: E402

QUICK = int(os.environ.get("AGRISPRAY_FUZZ_QUICK", "200"))
DEEP = int(os.environ.get("AGRISPRAY_FUZZ_EXAMPLES", "10000"))

AGRI_GYM = str(Path(__file__).resolve().parents[1] / "agri_gym")
FORMATS = ("geojson", "kml", "gml", "wkt", "gpkg", "shp")
M_PER_DEG = 111_320.0


def _profile(n: int) -> Callable[[Any], Any]:
    return settings(
        max_examples=n,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=list(HealthCheck),
    )


def outcome(fn: Callable[[], Any]) -> Any:
    """``fn()``, or the ValueError/TypeError it raised, checked to be agri_gym's own."""
    with watchdog():
        try:
            return fn()
        except (ValueError, TypeError) as exc:
            tb = exc.__traceback__
            while tb is not None and tb.tb_next is not None:
                tb = tb.tb_next
            where = tb.tb_frame.f_code.co_filename if tb is not None else "?"
            assert where.startswith(AGRI_GYM), f"{type(exc).__name__} from {where}: {exc}"
            # a library's own subclass (UnicodeDecodeError, JSONDecodeError) is not a refusal
            # that agri_gym wrote: the deep run's UnicodeDecodeError from a GeoPackage's text
            own = type(exc) in (ValueError, TypeError) or type(exc).__module__.startswith(
                "agri_gym"
            )
            assert own, f"{type(exc).__name__} passed through agri_gym: {exc}"
            assert len(str(exc)) >= 12, f"a message that names nothing: {exc!r}"
            if currently_in_test_context():
                event(f"refused ({type(exc).__name__})")
            return exc


# ------------------------------------------------------------------- valid seed files
def _rect(lon: float, lat: float, w_m: float, h_m: float) -> list[list[float]]:
    dx, dy = w_m / (M_PER_DEG * math.cos(math.radians(lat))), h_m / M_PER_DEG
    return [[lon, lat], [lon + dx, lat], [lon + dx, lat + dy], [lon, lat + dy], [lon, lat]]


def _hole(ring: list[list[float]]) -> list[list[float]]:
    (x0, y0), (x1, _), (_, y1) = ring[0], ring[1], ring[2]
    cx, cy, rx, ry = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 8, (y1 - y0) / 8
    return [[cx - rx, cy - ry], [cx - rx, cy + ry], [cx + rx, cy + ry], [cx + rx, cy - ry],
            [cx - rx, cy - ry]]  # fmt: skip


def _coords_kml(ring: list[list[Any]]) -> str:
    return " ".join(",".join(str(v) for v in p) + ",0" for p in ring)


def render(fmt: str, rings: list[list[list[Any]]], crs: str = "") -> dict[str, bytes]:
    """A boundary file of one polygon: ``{suffix: bytes}`` (a shapefile has three)."""
    if fmt == "geojson":
        obj: dict[str, Any] = {"type": "Feature", "properties": {"name": "p"},
                               "geometry": {"type": "Polygon", "coordinates": rings}}  # fmt: skip
        if crs:
            obj["crs"] = {"type": "name", "properties": {"name": crs}}
        return {".geojson": json.dumps(obj).encode()}
    if fmt == "kml":
        inner = "".join(
            f"<innerBoundaryIs><LinearRing><coordinates>{_coords_kml(r)}</coordinates>"
            "</LinearRing></innerBoundaryIs>"
            for r in rings[1:]
        )
        body = (
            '<?xml version="1.0" encoding="UTF-8"?><kml xmlns="http://www.opengis.net/kml/2.2">'
            "<Document><Placemark><name>p</name><Polygon><outerBoundaryIs><LinearRing>"
            f"<coordinates>{_coords_kml(rings[0])}</coordinates></LinearRing></outerBoundaryIs>"
            f"{inner}</Polygon></Placemark></Document></kml>"
        )
        return {".kml": body.encode()}
    if fmt == "gml":

        def pos(r: list[list[Any]]) -> str:
            return " ".join(f"{p[0]} {p[1]}" for p in r)

        inner = "".join(
            f"<gml:interior><gml:LinearRing><gml:posList>{pos(r)}</gml:posList></gml:LinearRing>"
            "</gml:interior>"
            for r in rings[1:]
        )
        srs = f' srsName="{crs}"' if crs else ""
        body = (
            '<?xml version="1.0"?><Field xmlns:gml="http://www.opengis.net/gml" id="b">'
            f"<gml:Polygon{srs}><gml:exterior><gml:LinearRing><gml:posList>{pos(rings[0])}"
            f"</gml:posList></gml:LinearRing></gml:exterior>{inner}</gml:Polygon></Field>"
        )
        return {".gml": body.encode()}
    if fmt == "wkt":
        text = ", ".join("(" + ", ".join(f"{p[0]} {p[1]}" for p in r) + ")" for r in rings)
        return {".wkt": f"POLYGON ({text})\n".encode()}
    if fmt == "gpkg":
        return {".gpkg": _gpkg_bytes(_wkb_polygon(rings), 4326 if not crs else 32632)}
    return _shp_bytes(rings, crs)


def _wkb_polygon(rings: list[list[list[Any]]]) -> bytes:
    out = struct.pack("<BII", 1, 3, len(rings))
    for r in rings:
        out += struct.pack("<I", len(r)) + b"".join(struct.pack("<dd", p[0], p[1]) for p in r)
    return out


def _gpkg_bytes(wkb: bytes, srs_id: int, table: str = "parcels") -> bytes:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "f.gpkg"
        con = sqlite3.connect(path)
        con.execute(
            "CREATE TABLE gpkg_spatial_ref_sys (srs_name TEXT, srs_id INTEGER PRIMARY KEY, "
            "organization TEXT, organization_coordsys_id INTEGER, definition TEXT)"
        )
        con.execute(
            "CREATE TABLE gpkg_geometry_columns (table_name TEXT, column_name TEXT, "
            "geometry_type_name TEXT, srs_id INTEGER, z TINYINT, m TINYINT)"
        )
        con.execute("INSERT INTO gpkg_spatial_ref_sys VALUES ('x', ?, 'EPSG', ?, 'x')",
                    (srs_id, srs_id))  # fmt: skip
        con.execute("INSERT INTO gpkg_geometry_columns VALUES (?, 'geom', 'POLYGON', ?, 0, 0)",
                    (table, srs_id))  # fmt: skip
        quoted = '"' + table.replace('"', '""') + '"'
        con.execute(f"CREATE TABLE {quoted} (fid INTEGER PRIMARY KEY, geom BLOB, name TEXT)")
        blob = b"GP\x00\x01" + struct.pack("<i", srs_id) + wkb
        con.execute(f"INSERT INTO {quoted} (geom, name) VALUES (?, 'p')", (blob,))
        con.commit()
        con.close()
        return path.read_bytes()


def _shp_bytes(rings: list[list[list[Any]]], prj: str = "") -> dict[str, bytes]:
    shp, shx, dbf = io.BytesIO(), io.BytesIO(), io.BytesIO()
    with shapefile.Writer(shp=shp, shx=shx, dbf=dbf, shapeType=shapefile.POLYGON) as wr:
        wr.field("name", "C")
        # the shapefile's ring order: the exterior clockwise, holes counter-clockwise
        parts = [[tuple(p[:2]) for p in r[::-1]] for r in rings if r]
        wr.poly(parts) if parts else wr.null()
        wr.record("p")
    out = {".shp": shp.getvalue(), ".shx": shx.getvalue(), ".dbf": dbf.getvalue()}
    if prj:
        out[".prj"] = prj.encode()
    return out


def write_files(folder: Path, files: dict[str, bytes]) -> Path:
    """The files under one fresh stem in ``folder``; the path of the main one."""
    fd, name = tempfile.mkstemp(dir=folder, prefix="f")
    os.close(fd)
    os.unlink(name)
    for suffix, data in files.items():
        Path(name + suffix).write_bytes(data)
    main = next(s for s in files if s not in (".shx", ".dbf", ".prj"))
    return Path(name + main)


# ------------------------------------------------------------------------ strategies
SPECIAL = ["NaN", "nan", "Infinity", "-Infinity", "inf", "1e309", "1e308", "-1e308",
           "1" + "0" * 400, "1" + "0" * 5000, "0", "-0", "", "null", "true", "[]", "{}", '"x"',
           "[[", "]]", ",",
           "1e-320", "180.0000001", "-90.5", "500000", "5700000"]  # fmt: skip
CRS_NAMES = ["", "EPSG:4326", "urn:ogc:def:crs:OGC:1.3:CRS84", "EPSG:32632", "EPSG:3857",
             "EPSG:99999", "garbage", "EPSG:4258", "+proj=utm +zone=32", "EPSG:",
             "\x00"]  # fmt: skip


@st.composite
def rings(draw: st.DrawFn) -> list[list[list[Any]]]:
    """A field's rings in lon/lat, then perhaps made bad in one way."""
    lon = draw(st.floats(-10.0, 30.0))
    lat = draw(st.floats(35.0, 65.0))
    outer = _rect(lon, lat, draw(st.floats(40.0, 400.0)), draw(st.floats(40.0, 400.0)))
    rs = [outer, _hole(outer)] if draw(st.booleans()) else [outer]
    kind = draw(st.sampled_from(
        ["valid", "valid", "valid", "bowtie", "unclosed", "empty", "two", "same", "hole_out",
         "huge", "nan", "inf", "utm", "dup", "reversed", "hole_cross", "tiny"]
    ))  # fmt: skip
    r = [list(p) for p in rs[0]]
    if kind == "bowtie":
        r[1], r[2] = r[2], r[1]
    elif kind == "unclosed":
        r = r[:-1]
    elif kind == "empty":
        r = []
    elif kind == "two":
        r = r[:2]
    elif kind == "same":
        r = [r[0]] * 5
    elif kind == "hole_out":
        rs = [r, [[x + 1.0, y] for x, y in _hole(r)]]
    elif kind == "hole_cross":
        rs = [r, [[x + (r[1][0] - r[0][0]) * 0.5, y] for x, y in _hole(r)]]
    elif kind == "huge":
        r[2][draw(st.integers(0, 1))] = draw(st.sampled_from([1e308, -1e308, 1e30, 1e16, 181.0]))
    elif kind == "nan":
        r[1][0] = float("nan")
    elif kind == "inf":
        r[1][1] = float("inf")
    elif kind == "utm":
        r = [[500_000.0 + (x - r[0][0]) * 7e4, 5_700_000.0 + (y - r[0][1]) * 1e5] for x, y in r]
    elif kind == "dup":
        r = [r[0], r[0], *r[1:], r[-1]]
    elif kind == "reversed":
        r = r[::-1]
    elif kind == "tiny":
        r = [[x * 1e-12, y * 1e-12] for x, y in r]
    event(f"rings: {kind}")
    return [r, *rs[1:]] if kind not in ("hole_out", "hole_cross") else rs


def _mutate_bytes(draw: st.DrawFn, data: bytes, text: bool) -> bytes:
    for _ in range(draw(st.integers(0, 4))):
        n = len(data)
        op = draw(st.sampled_from(["cut", "flip", "set", "insert", "delete", "splice", "token",
                                   "token", "nest", "unnest"]))  # fmt: skip
        i = draw(st.integers(0, max(n - 1, 0)))
        if op == "cut":
            data = data[:i]
        elif op == "flip" and n:
            data = data[:i] + bytes([data[i] ^ (1 << draw(st.integers(0, 7)))]) + data[i + 1 :]
        elif op == "set" and n:
            data = data[:i] + bytes([draw(st.integers(0, 255))]) + data[i + 1 :]
        elif op == "insert":
            data = data[:i] + draw(st.binary(min_size=1, max_size=16)) + data[i:]
        elif op == "delete":
            data = data[:i] + data[i + draw(st.integers(1, 64)) :]
        elif op == "splice" and n:
            j = draw(st.integers(i, n))
            data = data[:i] + data[i:j] * draw(st.integers(0, 3)) + data[j:]
        elif op == "token" and text:
            toks = data.split(b" ")
            k = draw(st.integers(0, len(toks) - 1))
            toks[k] = draw(st.sampled_from(SPECIAL)).encode()
            data = b" ".join(toks)
        elif op in ("nest", "unnest") and text:
            pair = draw(
                st.sampled_from([(b"[", b"]"), (b"(", b")"), (b"<a>", b"</a>"), (b"{", b"}")])
            )
            depth = draw(st.sampled_from([1, 2, 40, 1000, 5000, 100_000]))
            if op == "nest":
                data = data[:i] + pair[0] * depth + data[i:] + pair[1] * depth
            else:
                data = data.replace(pair[draw(st.integers(0, 1))], b"", draw(st.integers(1, 3)))
    return data


@st.composite
def boundary_files(draw: st.DrawFn, fmt: str | None = None) -> dict[str, bytes]:
    """A (perhaps mutated) boundary file of any format, or a hostile special one."""
    fmt = fmt or draw(st.sampled_from(FORMATS))
    special = draw(st.integers(0, 9)) == 0
    if special:
        return _special(draw, fmt)
    crs = draw(st.sampled_from(CRS_NAMES)) if draw(st.integers(0, 4)) == 0 else ""
    files = render(fmt, draw(rings()), crs)
    if draw(st.integers(0, 2)):  # two in three mutated
        key = draw(st.sampled_from(sorted(files)))
        files[key] = _mutate_bytes(draw, files[key], fmt not in ("gpkg", "shp"))
    event(f"format: {fmt}")
    return files


def _deep_wkb(depth: int) -> bytes:
    return struct.pack("<BII", 1, 7, 1) * depth + struct.pack("<BIdd", 1, 1, 6.0, 51.0)


def _special(draw: st.DrawFn, fmt: str) -> dict[str, bytes]:
    event(f"special: {fmt}")
    depth = draw(st.sampled_from([MAX_NESTING + 1, 5000, 100_000]))
    if fmt == "geojson":
        return {".geojson": draw(st.sampled_from([
            b"[" * depth + b"]" * depth,
            b'{"type":"GeometryCollection","geometries":[' * depth + b"]}" * depth,
            b'{"type":"Polygon","coordinates":' + b"[" * depth + b"]" * depth + b"}",
            b'{"type":"FeatureCollection","features":5}', b"5", b"\xff\xfe", b"",
        ]))}  # fmt: skip
    if fmt in ("kml", "gml"):
        return {f".{fmt}": draw(st.sampled_from([BILLION_LAUGHS, EXTERNAL, DTD,
                                                 b"<a>" * depth + b"</a>" * depth]))}  # fmt: skip
    if fmt == "wkt":
        return {".wkt": b"GEOMETRYCOLLECTION(" * depth + b"POINT(1 2)" + b")" * depth}
    if fmt == "gpkg":
        return {".gpkg": _gpkg_bytes(_deep_wkb(depth), 4326)}
    return {".shp": b"5"}


BILLION_LAUGHS = (
    b'<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
    + b"".join(
        f'<!ENTITY lol{k} "{("&lol" + (str(k - 1) if k > 1 else "") + ";") * 10}">'.encode()
        for k in range(1, 10)
    )
    + b']><kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><name>&lol9;</name>'
    b"</Placemark></kml>"
)
EXTERNAL = (
    b'<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>'
    b"<kml><Placemark><name>&xxe;</name></Placemark></kml>"
)
DTD = b'<?xml version="1.0"?><!DOCTYPE kml SYSTEM "http://example.com/kml.dtd"><kml/>'

ZONE = {"type": "Polygon", "coordinates": [[[0.0, 0.0], [1e-4, 0.0], [1e-4, 1e-4], [0.0, 0.0]]]}
BAD_VALUES = [None, -1, 0, -0.0, 1e-300, 1e300, 10**400, float("nan"), float("inf"), "x", "5",
              [], {}, True, b"\x00", (1, 2, 3)]  # fmt: skip


def zones() -> st.SearchStrategy[Any]:
    return st.one_of(
        st.none(),
        st.sampled_from([{}, [], [{}], [5], "nowhere.geojson", "x.txt", 5, [None], ZONE, [ZONE],
                         [{"type": "Polygon", "coordinates": [[[math.nan, 0], [1, 1], [2, 0]]]}],
                         [{"type": "Point", "coordinates": [1e308, 0]}],
                         [{"type": "GeometryCollection", "geometries": [ZONE] * 3}],
                         [shapely.Point(0.0, 0.0)], [shapely.Polygon()],
                         shapely.box(0, 0, 1e-4, 1e-4)]),
    )  # fmt: skip


def options() -> st.SearchStrategy[dict[str, Any]]:
    """Keyword options of read_field / field_from_polygon, sane and insane."""
    sane: dict[str, st.SearchStrategy[Any]] = {
        "swath_m": st.sampled_from([None, 2.5, 5.0, 10.0, 30.0]),
        "holes": st.sampled_from(["no-spray", "no-fly"]),
        "buffer_m": st.sampled_from([0.0, 1.0, 3.0]),
        "margin_m": st.sampled_from([0.0, 1.0, 2.0]),
        "headland_passes": st.integers(0, 3),
        "angle": st.one_of(st.just("auto"), st.floats(-360, 360)),
        "start": st.sampled_from([None, (0.0, 0.0), (6.0, 51.0), (1e308, 0.0), "ab", (1, 2, 3)]),
        "no_fly": zones(),
        "no_spray": zones(),
        "allow_unreachable": st.booleans(),
        "max_cells": st.sampled_from([MAX_CELLS, 10, 1]),
    }
    picked = st.fixed_dictionaries({}, optional=sane)
    insane = st.dictionaries(
        st.sampled_from([*sane, "nonsense"]), st.sampled_from(BAD_VALUES), max_size=2
    )
    return st.tuples(picked, insane, st.booleans()).map(
        lambda t: {**t[0], **(t[1] if t[2] else {})}
    )


CELLS = st.one_of(st.sampled_from([5.0, 5.0, 10.0, 20.0]), st.sampled_from(BAD_VALUES))


# ------------------------------------------------------------------- the properties
@pytest.fixture
def tally(request: pytest.FixtureRequest) -> Iterator[Tally]:
    """The counts of one fuzz test (``test_<entry>_<depth>``; :mod:`fuzz_tally`)."""
    entry, _, depth = request.node.originalname.removeprefix("test_").rpartition("_")
    with tallied(entry, depth, hang_s=None) as counts:  # outcome() keeps its own watchdog
        yield counts


@pytest.fixture(scope="module")
def fuzz_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def label(got: Any, valid: str) -> str:
    """The outcome's name in the counts: the refusal's type, or ``valid``."""
    if isinstance(got, Exception):
        return type(got).__name__
    event(valid)
    return valid


def check_read_features(files: dict[str, bytes], folder: Path) -> str:
    got = outcome(lambda: read_features(write_files(folder, files)))
    if not isinstance(got, Exception):
        assert got and all(isinstance(f, Feature) for f in got)
    return label(got, "read")


def check_read_boundary(files: dict[str, bytes], feature: Any, crs: Any, folder: Path) -> str:
    got = outcome(lambda: read_boundary(write_files(folder, files), feature=feature, crs=crs))
    if not isinstance(got, Exception):
        geom, got_crs = got
        assert geom.is_valid and geom.area > 0 and got_crs in ("EPSG:4326", "planar")
    return label(got, "a polygon")


def check_read_field(files: dict[str, bytes], cell: Any, opts: dict[str, Any], folder: Path) -> str:
    got = outcome(lambda: read_field(write_files(folder, files), cell, **opts))
    if not isinstance(got, Exception):
        assert isinstance(got, Field) and got.n_cells <= opts.get("max_cells", MAX_CELLS)
    return label(got, "a Field")


@st.composite
def polygons(draw: st.DrawFn) -> Any:
    """What a caller might pass as the geometry: shapely polygons good and bad, or not one."""
    rs = draw(rings())
    kind = draw(st.sampled_from(["polygon", "polygon", "multi", "raw", "line", "nothing"]))
    try:
        if kind == "polygon":
            return shapely.Polygon(rs[0], rs[1:])
        if kind == "multi":
            return shapely.MultiPolygon([shapely.Polygon(rs[0], rs[1:])])
        if kind == "line":
            return shapely.LineString(rs[0])
    except (ValueError, shapely.errors.GEOSException):
        pass  # shapely refused to build it: pass the raw coordinates instead
    return draw(st.sampled_from([rs, None, "POLYGON", 5, {"type": "Polygon", "coordinates": rs}]))


def check_field_from_polygon(geom: Any, cell: Any, crs: Any, opts: dict[str, Any]) -> str:
    got = outcome(lambda: field_from_polygon(geom, cell, crs=crs, **opts))
    if not isinstance(got, Exception):
        assert isinstance(got, Field)
    return label(got, "a Field")


FEATURE = st.sampled_from([None, None, 0, 1, -1, 10**400, {"name": "p"}, {"name": "q"}, {5: 1},
                           {"name": [1]}, "0", 1.0, True, [0]])  # fmt: skip
CRS_OPTION = st.sampled_from([None, None, "planar", "EPSG:4326", "EPSG:32632", "EPSG:3857",
                              "garbage", "", "EPSG:99999", 5, ["EPSG:4326"]])  # fmt: skip
FROM_POLYGON_CRS = st.sampled_from(["EPSG:4326", "EPSG:4326", "planar", "garbage", None, 5])


@_profile(QUICK)
@given(files=boundary_files())
def test_read_features_quick(tally: Tally, files: dict[str, bytes], fuzz_dir: Path) -> None:
    tally.run(lambda: check_read_features(files, fuzz_dir))


@_profile(QUICK)
@given(files=boundary_files(), feature=FEATURE, crs=CRS_OPTION)
def test_read_boundary_quick(
    tally: Tally, files: dict[str, bytes], feature: Any, crs: Any, fuzz_dir: Path
) -> None:
    tally.run(lambda: check_read_boundary(files, feature, crs, fuzz_dir))


@_profile(QUICK)
@given(files=boundary_files(), cell=CELLS, opts=options())
def test_read_field_quick(
    tally: Tally, files: dict[str, bytes], cell: Any, opts: dict[str, Any], fuzz_dir: Path
) -> None:
    tally.run(lambda: check_read_field(files, cell, opts, fuzz_dir))


@_profile(QUICK)
@given(geom=polygons(), cell=CELLS, crs=FROM_POLYGON_CRS, opts=options())
def test_field_from_polygon_quick(
    tally: Tally, geom: Any, cell: Any, crs: Any, opts: dict[str, Any]
) -> None:
    tally.run(lambda: check_field_from_polygon(geom, cell, crs, opts))


@pytest.mark.slow
@_profile(DEEP)
@given(files=boundary_files())
def test_read_features_deep(tally: Tally, files: dict[str, bytes], fuzz_dir: Path) -> None:
    tally.run(lambda: check_read_features(files, fuzz_dir))


@pytest.mark.slow
@_profile(DEEP)
@given(files=boundary_files(), feature=FEATURE, crs=CRS_OPTION)
def test_read_boundary_deep(
    tally: Tally, files: dict[str, bytes], feature: Any, crs: Any, fuzz_dir: Path
) -> None:
    tally.run(lambda: check_read_boundary(files, feature, crs, fuzz_dir))


@pytest.mark.slow
@_profile(DEEP)
@given(files=boundary_files(), cell=CELLS, opts=options())
def test_read_field_deep(
    tally: Tally, files: dict[str, bytes], cell: Any, opts: dict[str, Any], fuzz_dir: Path
) -> None:
    tally.run(lambda: check_read_field(files, cell, opts, fuzz_dir))


@pytest.mark.slow
@_profile(DEEP)
@given(geom=polygons(), cell=CELLS, crs=FROM_POLYGON_CRS, opts=options())
def test_field_from_polygon_deep(
    tally: Tally, geom: Any, cell: Any, crs: Any, opts: dict[str, Any]
) -> None:
    tally.run(lambda: check_field_from_polygon(geom, cell, crs, opts))


@_profile(max(QUICK // 8, 12))
@given(
    fmt=st.sampled_from(FORMATS),
    lon=st.floats(-10.0, 30.0),
    lat=st.floats(35.0, 65.0),
    w=st.floats(60.0, 300.0),
    h=st.floats(60.0, 300.0),
    hole=st.booleans(),
)
def test_valid_files_give_a_field_of_their_area(
    fmt: str, lon: float, lat: float, w: float, h: float, hole: bool, fuzz_dir: Path
) -> None:
    outer = _rect(lon, lat, w, h)
    rs = [outer, _hole(outer)] if hole else [outer]
    with watchdog():
        fld = read_field(write_files(fuzz_dir, render(fmt, rs)), 5.0)
    assert isinstance(fld, Field) and fld.n_targets > 0
    want = w * h * (1 - (1 / 16 if hole else 0))
    assert fld.georef.stats["polygon_area_m2"] == pytest.approx(want, rel=0.01)


@_profile(QUICK)
@given(plan=st.recursive(
    st.none() | st.booleans() | st.integers(-(10**400), 10**400) | st.floats()
    | st.text(max_size=5),
    lambda kids: st.lists(kids, max_size=8) | st.dictionaries(
        st.sampled_from(["fileType", "version", "mission", "items", "geoFence", "rallyPoints",
                         "polygons", "circles", "points", "params", "frame", "command",
                         "plannedHomePosition", "polygon", "inclusion", "type", "autoContinue"]),
        kids, max_size=8),
    max_leaves=40,
))  # fmt: skip
def test_validate_plan_lists_problems_and_never_raises(plan: Any) -> None:
    with watchdog():
        problems = validate_plan(plan if isinstance(plan, dict) else {"mission": plan})
        assert isinstance(problems, list) and all(isinstance(p, str) for p in problems)
        assert isinstance(validate_plan(json.dumps({"mission": plan}, default=str)), list)
    if problems:
        with pytest.raises(ValueError, match=r"invalid \.plan"):
            check_plan(plan if isinstance(plan, dict) else {"mission": plan})


# -------------------------------------------------------------- the issue's findings
def test_the_issue_25_inputs_are_value_errors(tmp_path: Path) -> None:
    sq = _rect(6.0, 51.0, 100.0, 100.0)
    nan = [list(p) for p in sq]
    nan[1][0] = float("nan")
    deep, good = b"[" * 5000 + b"]" * 5000, render("geojson", [sq])
    cases: dict[str, tuple[Callable[[], Any], str]] = {
        "a NaN vertex": (lambda: read_field(write_files(tmp_path, render("geojson", [nan]))),
                         "not finite"),
        "nested 5,000 deep": (lambda: read_field(write_files(tmp_path, {".geojson": deep})),
                              "nested too deep"),
        'crs="garbage"': (lambda: read_field(write_files(tmp_path, good), crs="garbage"),
                          "unknown CRS"),
        "a .shp holding 5": (lambda: read_field(write_files(tmp_path, {".shp": b"5"})),
                             "cannot read shapefile"),
        "no_fly={}": (lambda: read_field(write_files(tmp_path, render("geojson", [sq])), no_fly={}),
                      "no_fly entry 0"),
        "cell_width_m=10**400": (lambda: read_field(write_files(tmp_path, render("geojson", [sq])),
                                                    cell_width_m=10**400), "cell_width_m"),
    }  # fmt: skip
    for label, (call, words) in cases.items():
        got = outcome(call)
        assert isinstance(got, ValueError), label
        assert words in str(got), (label, str(got))


def test_deep_wkt_and_wkb_are_refused_before_geos_reads_them(tmp_path: Path) -> None:
    # each crashed the interpreter (a segfault in GEOS's recursive readers) before the checks
    deep = b"GEOMETRYCOLLECTION(" * 100_000 + b"POINT(1 2)" + b")" * 100_000
    with pytest.raises(ValueError, match=r"nested \d{6} deep \(at most 32\)"):
        read_features(write_files(tmp_path, {".wkt": deep}))
    with pytest.raises(ValueError, match=f"nested over {MAX_NESTING} deep"):
        read_features(write_files(tmp_path, {".gpkg": _gpkg_bytes(_deep_wkb(100_000), 4326)}))
    # nesting within the limit still reads (and is then not a polygon)
    ok = b"GEOMETRYCOLLECTION(" * 10 + b"POINT(1 2)" + b")" * 10
    assert read_features(write_files(tmp_path, {".wkt": ok}))[0].geometry.geom_type == (
        "GeometryCollection"
    )


# ------------------------------------------------------------------------ XML attacks
@contextlib.contextmanager
def bounded(cpu_s: float, peak_bytes: int) -> Iterator[None]:
    """Fail unless the block stays under ``cpu_s`` of CPU and ``peak_bytes`` of allocations."""
    tracemalloc.start()
    t0 = time.process_time()
    try:
        yield
    finally:
        cpu = time.process_time() - t0
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    assert cpu < cpu_s, f"{cpu:.2f} s of CPU"
    assert peak < peak_bytes, f"{peak / 1e6:.1f} MB allocated at the peak"


@pytest.mark.parametrize("suffix", [".kml", ".gml"])
def test_billion_laughs_is_refused_in_under_a_second_and_100_mb(
    suffix: str, tmp_path: Path
) -> None:
    path = write_files(tmp_path, {suffix: BILLION_LAUGHS})  # 10^9 "lol"s: 3 GB expanded
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with bounded(1.0, 100_000_000), pytest.raises(ValueError, match="refused: the XML holds a DTD"):
        read_field(path)
    # the high-water mark of the whole process did not grow by 100 MB either
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 100_000  # kB


@pytest.mark.parametrize("suffix", [".kml", ".gml"])
def test_external_entities_and_dtds_are_refused(suffix: str, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="refused: the XML holds a DTD") as err:
        read_features(write_files(tmp_path, {suffix: EXTERNAL}))
    assert "root:" not in str(err.value)
    with pytest.raises(ValueError, match=r"a DTD"):
        read_features(write_files(tmp_path, {suffix: DTD}))


# ------------------------------------------------------------------------- the limits
@pytest.mark.parametrize("suffix", [".geojson", ".kml", ".gml", ".wkt", ".gpkg", ".shp"])
def test_a_file_over_the_size_limit_is_refused_before_it_is_read(
    suffix: str, tmp_path: Path
) -> None:
    path = tmp_path / f"big{suffix}"
    with open(path, "wb") as fh:  # sparse: no disk used
        fh.truncate(MAX_FILE_BYTES + 1)
    with (
        bounded(1.0, 1_000_000),
        pytest.raises(ValueError, match="over the limit of 50,000,000 bytes"),
    ):
        read_features(path)


def _long_ring(n: int) -> list[list[float]]:
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    ring = np.stack([6.0 + 1e-3 * np.cos(t), 51.0 + 1e-3 * np.sin(t)], axis=1).tolist()
    return [*ring, ring[0]]


@pytest.mark.parametrize("fmt", FORMATS)
def test_a_ring_over_the_vertex_limit_is_refused(fmt: str, tmp_path: Path) -> None:
    files = render(fmt, [_long_ring(MAX_RING_VERTICES + 1)])
    with bounded(30.0, 300_000_000), pytest.raises(ValueError, match="200,000"):
        read_features(write_files(tmp_path, files))


def test_a_ring_at_the_vertex_limit_reads(tmp_path: Path) -> None:
    ring = _long_ring(MAX_RING_VERTICES - 1)
    geom, _ = read_boundary(write_files(tmp_path, render("geojson", [ring])))
    assert len(geom.exterior.coords) == MAX_RING_VERTICES


def test_a_grid_over_max_cells_is_refused_before_any_cell_is_made() -> None:
    big = shapely.box(0.0, 0.0, 10_000.0, 10_000.0)  # 4,000,000 cells of 5 m
    with bounded(5.0, 20_000_000), pytest.raises(ValueError, match="at most 250,000") as err:
        build_grid(big, "planar", 5.0, angle=0)
    assert "2,001 x 2,001 = 4,004,001 cells" in str(err.value)
    # max_cells overrides the default either way
    small = shapely.box(0.0, 0.0, 200.0, 100.0)  # 40 x 20 = 800 cells at most
    with pytest.raises(ValueError, match="at most 500"):
        build_grid(small, "planar", 5.0, angle=0, max_cells=500)
    assert build_grid(small, "planar", 5.0, angle=0, max_cells=1000).kinds.size <= 1000
    with pytest.raises(ValueError, match="max_cells"):
        build_grid(small, "planar", 5.0, max_cells=0)


def test_the_public_parcels_grid_at_5_m_whatever_the_angle() -> None:
    files = sorted(shared_data("parcels").glob("*/*.geojson"))
    assert len(files) == 43
    worst = 0.0
    for path in files:
        geom, _ = read_boundary(path)
        lon, lat = shapely.get_coordinates(geom).T
        x, y = lon * M_PER_DEG * math.cos(math.radians(lat.mean())), lat * M_PER_DEG
        # no grid of any angle is wider or taller than the bounding box's diagonal (+1% for
        # the local projection here against UTM)
        diag = math.hypot(np.ptp(x), np.ptp(y)) * 1.01
        worst = max(worst, (diag / 5.0 + 1.0) ** 2)
    assert worst < MAX_CELLS, worst


def test_a_looping_geopackage_view_is_stopped(tmp_path: Path) -> None:
    path = tmp_path / "loop.gpkg"
    path.write_bytes(_gpkg_bytes(_wkb_polygon([_rect(6.0, 51.0, 100, 100)]), 4326))
    con = sqlite3.connect(path)
    con.execute("DROP TABLE gpkg_geometry_columns")
    con.execute(
        "CREATE VIEW gpkg_geometry_columns AS WITH RECURSIVE c(x) AS (SELECT 1 UNION ALL "
        "SELECT x + 1 FROM c) SELECT 'parcels' AS table_name, 'geom' AS column_name, "
        "4326 AS srs_id FROM c WHERE x < 0"
    )
    con.commit()
    con.close()
    with watchdog(), pytest.raises(ValueError, match="too much work"):
        read_features(path)


def test_a_hostile_table_name_is_quoted(tmp_path: Path) -> None:
    name = 'p" ; DROP TABLE gpkg_spatial_ref_sys; --'
    path = write_files(tmp_path, {".gpkg": _gpkg_bytes(_wkb_polygon([_rect(6.0, 51.0, 100, 100)]),
                                                       4326, table=name)})  # fmt: skip
    before = path.read_bytes()
    (feat,) = read_features(path)
    assert feat.properties["layer"] == name and feat.geometry.geom_type == "Polygon"
    assert path.read_bytes() == before


# ---------------------------------------------------------------------------- atheris
def _atheris_main(argv: list[str]) -> None:  # pragma: no cover - runs in a child process
    import atheris

    with atheris.instrument_imports(include=["agri_gym"]):
        from agri_gym.geo import read_features as fuzz_read

    folder = Path(tempfile.mkdtemp(prefix="atheris-geo-"))
    suffixes = [".geojson", ".kml", ".gml", ".wkt", ".gpkg", ".shp"]

    def one_input(data: bytes) -> None:
        fdp = atheris.FuzzedDataProvider(data)
        path = folder / f"f{suffixes[fdp.ConsumeIntInRange(0, len(suffixes) - 1)]}"
        path.write_bytes(fdp.ConsumeBytes(fdp.remaining_bytes()))
        with contextlib.suppress(ValueError, TypeError):  # the contract: anything else fails
            fuzz_read(path)

    atheris.Setup(argv, one_input)
    atheris.Fuzz()


@pytest.mark.slow
def test_atheris_runs_on_the_file_readers(tmp_path: Path) -> None:
    pytest.importorskip("atheris")
    runs = int(os.environ.get("AGRISPRAY_ATHERIS_RUNS", "20000"))
    res = subprocess.run(
        [sys.executable, __file__, f"-atheris_runs={runs}", "-max_len=4096", "-seed=25"],
        capture_output=True, text=True, timeout=3600, cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(Path(AGRI_GYM).parent)},
    )  # fmt: skip
    print(res.stderr[-2000:])
    assert res.returncode == 0, res.stderr[-4000:]


if __name__ == "__main__":  # pragma: no cover
    _atheris_main(sys.argv)
