"""The ``agri-spray`` argument parser and the converters of its option values.

A converter raises ``argparse.ArgumentTypeError`` with a message naming the bad value, so argparse
prints one clear line and exits with status 2.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

from agri_gym.checks import check_positive_float, check_positive_int, check_seed

__all__ = [
    "DEFAULT_PLANNER",
    "FIELD_HELP",
    "GEO_MOTION",
    "GEO_TIME_LIMIT_S",
    "MAX_SEED",
    "MAX_SEEDS",
    "TILES_HELP",
    "angle",
    "build_parser",
    "count_arg",
    "count_or_zero_arg",
    "crs_arg",
    "csv_list",
    "feature",
    "length_arg",
    "lonlat_arg",
    "metres",
    "override",
    "param",
    "seconds_arg",
    "seed_arg",
    "seed_list",
]

#: ``agri-spray plan``'s planner when none is named: the best tours under stop-and-turn flight
#: on the real parcels (docs/parcels.md).
DEFAULT_PLANNER = "qubo"
#: The motion model of a boundary file's drone in ``agri-spray plan``: a real drone stops to
#: turn, so turns cost time and the planners avoid them.
GEO_MOTION = "stop-and-turn"
#: The most seeds one ``agri-spray bench`` takes (``--seeds``): more is a typo, not a plan.
MAX_SEEDS = 10_000
#: The largest seed (numpy, numba and torch all take a 64-bit signed seed).
MAX_SEED = 2**63 - 1
#: ``agri-spray plan``'s planner budget for a boundary file, so that file to mission stays
#: within half a minute on the biggest parcels.
GEO_TIME_LIMIT_S = 10.0


def csv_list(text: str) -> list[str]:
    """A comma-separated list of non-empty items."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
    return items


def _checked(
    text: str, parse: Callable[[str], Any], check: Callable[[Any, str], Any], what: str
) -> Any:
    """``text`` parsed and checked by the one validator (:mod:`agri_gym.checks`)."""
    try:
        return check(parse(text), "value")
    except (ValueError, OverflowError):
        raise argparse.ArgumentTypeError(f"expected {what}, got {_shown(text)}") from None


def seed_list(text: str) -> tuple[int, ...]:
    """``25,26`` or ``25-29`` (inclusive) or a mix: ``1,5-7``; each a valid seed.

    At most ``MAX_SEEDS`` seeds, counted before any list is made: ``1-1000000000`` is refused
    at once instead of filling the memory.
    """
    bad = argparse.ArgumentTypeError(
        f"malformed seeds {text!r}: expected non-negative ints like '25,26' or '25-29'"
    )
    spans: list[tuple[int, int]] = []
    try:
        for part in csv_list(text):
            lo_text, dash, hi_text = part.partition("-")
            lo = check_seed(int(lo_text))
            hi = check_seed(int(hi_text)) if dash else lo
            if lo is None or hi is None or hi < lo:
                raise ValueError
            spans.append((lo, hi))
    except ValueError:
        raise bad from None
    count = sum(hi - lo + 1 for lo, hi in spans)
    if count > MAX_SEEDS:
        raise argparse.ArgumentTypeError(
            f"too many seeds in {_shown(text)}: {count:,} (at most {MAX_SEEDS:,} in one run)"
        )
    if any(hi > MAX_SEED for _lo, hi in spans):
        raise argparse.ArgumentTypeError(
            f"seed out of range in {_shown(text)}: seeds go from 0 to {MAX_SEED:,} (2**63 - 1)"
        )
    return tuple(dict.fromkeys(s for lo, hi in spans for s in range(lo, hi + 1)))


def _shown(text: str, limit: int = 60) -> str:
    """``text`` quoted for a message, cut to ``limit`` characters (a huge value stays short)."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text)} chars)"


def seed_arg(text: str) -> int:
    """A seed: an integer from 0 to ``MAX_SEED``."""
    seed = int(_checked(text, int, lambda v, _: check_seed(v), "a non-negative integer seed"))
    if seed > MAX_SEED:
        raise argparse.ArgumentTypeError(
            f"seed out of range: {_shown(text)} (seeds go from 0 to {MAX_SEED:,})"
        )
    return seed


def seconds_arg(text: str) -> float:
    """A positive finite number of seconds."""
    return float(_checked(text, float, check_positive_float, "a positive number of seconds"))


def length_arg(text: str) -> float:
    """A positive finite number of metres."""
    return float(_checked(text, float, check_positive_float, "a positive number of metres"))


def count_arg(text: str) -> int:
    """A positive integer."""
    return int(_checked(text, int, check_positive_int, "a positive integer"))


def param(text: str) -> tuple[str, Any]:
    """``KEY=VALUE`` with the value read as JSON (a bare word stays a string)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw  # a bare word such as backend=local
    return key.strip(), value


def override(text: str) -> tuple[str, str, Any]:
    """``PLANNER.KEY=VALUE``: a setting for one planner of the line-up."""
    target, sep, rest = text.partition(".")
    key, value = param(rest) if sep else ("", None)
    if not sep or not target.strip() or not key:
        raise argparse.ArgumentTypeError(f"expected PLANNER.KEY=VALUE, got {text!r}")
    return target.strip(), key, value


class OneLineParser(argparse.ArgumentParser):
    """argparse's parser whose error stays one line on stderr (docs/reliability.md).

    A stray argument holding a line break is shown escaped, not as a second line.
    """

    def error(self, message: str) -> NoReturn:
        """Print the usage and ``message`` with every unprintable character escaped; exit 2."""
        shown = "".join(ch if ch.isprintable() else repr(ch)[1:-1] for ch in message)
        super().error(shown)


def build_parser() -> argparse.ArgumentParser:
    """The ``agri-spray`` argument parser (its subcommands' parsers are of the same class)."""
    parser = OneLineParser(
        prog="agri-spray",
        description="UAV coverage-spraying path planning: benchmark, plan and compare.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    _add_bench(sub)
    _add_plan(sub)
    _add_compare(sub)
    return parser


def _add_bench(sub: Any) -> None:
    """The ``bench`` command's options."""
    bench = sub.add_parser(
        "bench",
        help="run instances x planners x seeds, write rows, figures and the table",
        description="Run the benchmark: every row is re-scored by agri_gym.score_tour and "
        "appended to <results>/<run>/rows.jsonl as it finishes; a rerun resumes.",
    )
    bench.add_argument(
        "--suite",
        choices=("fields", "qubo", "energy"),
        default="fields",
        help="fields (default): planners on spraying fields; qubo: the general-QUBO suite "
        "guarding the engine (--instances: families qaplib,maxcut,dense or instance names; "
        "--planners: engine,dwave-sa,openjij; --seeds default 0-2; --time-limit default 2 s; "
        "--set engine.num_sweeps=N for a reproducible work budget; docs/engine.md); energy: "
        "each planner with objective energy against time on T40 fields (--instances: 0-7 or "
        "f0-f7; --planners: registry names; --time-limit default 8 s; docs/energy.md)",
    )
    bench.add_argument(
        "--quick",
        action="store_true",
        help="small honest subset (paper sizes + 2 irregular fields, 2 seeds, SA with 100 "
        "reads, GA with 100 generations; labelled as such)",
    )
    bench.add_argument(
        "--planners",
        type=csv_list,
        default=None,
        help="comma list of planner labels or registry names (default: the full line-up)",
    )
    bench.add_argument(
        "--instances",
        type=csv_list,
        default=None,
        help="comma list: 'paper', 'irregular', a size like 6x6, a suite field name or an "
        "ASCII field file (default: paper + irregular; --quick: paper + 2 irregular)",
    )
    bench.add_argument(
        "--seeds",
        type=seed_list,
        default=None,
        help="e.g. '25,26' or '25-29' (default 25-29; --quick 25,26)",
    )
    bench.add_argument(
        "--run-name", default=None, help="results sub-folder (default 'quick' or 'paper')"
    )
    bench.add_argument(
        "--results", type=Path, default=Path("results"), help="results folder (default ./results)"
    )
    bench.add_argument(
        "--executor",
        choices=("process", "ray", "serial"),
        default="process",
        help="local process pool (default), Ray tasks, or in-process serial",
    )
    bench.add_argument(
        "--workers",
        type=count_arg,
        default=1,
        help="parallel runs (default 1: timings are cleanest alone)",
    )
    bench.add_argument(
        "--address",
        default=None,
        help="Ray cluster address for --executor ray (default: a local Ray)",
    )
    bench.add_argument(
        "--motion",
        type=csv_list,
        default=None,
        help="motion model(s) the fields are flown and scored under: paper (default: distance "
        "/ speed) or stop-and-turn, or both as 'paper,stop-and-turn' (each instance under each)",
    )
    bench.add_argument(
        "--time-limit",
        type=seconds_arg,
        default=None,
        help="plan(time_limit_s=...) for every planner (default: each planner's own)",
    )
    bench.add_argument(
        "--reference-time-limit",
        type=seconds_arg,
        default=30.0,
        help="seconds fast-tsp and lkh each get for the reference of an instance of more than "
        "150 targets (default 30)",
    )
    bench.add_argument(
        "--exact-time-limit",
        type=seconds_arg,
        default=60.0,
        help="seconds the exact reference may take per instance (default 60)",
    )
    bench.add_argument(
        "--set",
        type=override,
        action="append",
        default=[],
        metavar="PLANNER.KEY=VALUE",
        help="override a planner parameter, e.g. sa.num_reads=300 (repeatable; the planner is "
        "relabelled and flagged custom)",
    )
    bench.add_argument("--no-progress", action="store_true", help="no progress bar")
    bench.add_argument(
        "--dry-run", action="store_true", help="print the plan and time estimate, run nothing"
    )
    bench.add_argument(
        "--figures-only",
        action="store_true",
        help="redraw figures and table from the existing rows, run nothing",
    )
    bench.add_argument(
        "--update-readme",
        action="store_true",
        help="rewrite README's bench-table block and copy figures to docs/figures",
    )
    bench.add_argument(
        "--readme",
        type=Path,
        default=None,
        help="README to update (default: the project's README.md)",
    )


FIELD_HELP = (
    "an ASCII field file, a size like 6x6, an irregular suite name, or a field boundary "
    "(.geojson/.json, .kml, .gml/.xml, .wkt, .gpkg, .shp; needs the geo extra)"
)
TILES_HELP = (
    "a map tile URL template (https://.../{z}/{x}/{y}.png) for the .html page, off by default "
    "in its layer switch (default: no tiles, the page loads nothing from any network)"
)


def _add_plan(sub: Any) -> None:
    """The ``plan`` command's options (and the geo ones, for a boundary file)."""
    plan = sub.add_parser("plan", help="plan one field, print flight time, validity and gap")
    plan.add_argument("--field", required=True, help=FIELD_HELP)
    plan.add_argument(
        "--planner",
        default=DEFAULT_PLANNER,
        help=f"registry name or bench label (default {DEFAULT_PLANNER}); with --drones K also "
        "a fleet planner (rl-fleet, fleet-mtsp, fleet-ortools, fleet-pyvrp)",
    )
    _add_run_options(plan)
    plan.add_argument(
        "--param",
        type=param,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="planner constructor parameter (repeatable)",
    )
    plan.add_argument(
        "--out",
        type=Path,
        action="append",
        default=[],
        help="an output, its format by the suffix (repeatable): .json the tour; .html the "
        "mission view (one offline page); for a boundary file the mission: .plan "
        "(QGroundControl), .waypoints (QGC WPL 110), .kml or .geojson",
    )
    plan.add_argument("--png", type=Path, default=None, help="draw the tour to this PNG")
    plan.add_argument(
        "--drones",
        type=count_arg,
        default=1,
        metavar="K",
        help="plan K drones from the one station (default 1): one mission file per drone "
        "(m.plan -> m-1.plan .. m-K.plan), the makespan and conflicts by score_fleet",
    )
    plan.add_argument(
        "--separation",
        type=length_arg,
        default=None,
        metavar="M",
        help="with --drones: the least distance between two drones in the air (default 10 m)",
    )
    plan.add_argument("--tiles", default=None, metavar="URL", help=TILES_HELP)
    plan.add_argument(
        "--no-reference",
        action="store_true",
        help="skip the reference of a drawn or generated field (no gap printed)",
    )
    plan.add_argument(
        "--reference",
        action="store_true",
        help="also solve a reference tour for a boundary file's field (off by default: it can "
        "take longer than the plan)",
    )
    _add_geo_options(plan, report=True)


def _add_compare(sub: Any) -> None:
    """The ``compare`` command's options: ``plan``'s run and geo options, several planners."""
    cmp = sub.add_parser(
        "compare",
        help="plan one field with two or more planners: a table and a side-by-side page",
        description="Plan FIELD with each --planner (the same seed and budget), score every "
        "tour with agri_gym.score_tour, print a table of their figures and write the missions "
        "side by side on one offline HTML page (--out FILE.html).",
    )
    cmp.add_argument("field", metavar="FIELD", help=FIELD_HELP)
    cmp.add_argument(
        "--planner",
        action="append",
        required=True,
        help="a registry name or bench label (give it two or more times)",
    )
    _add_run_options(cmp)
    cmp.add_argument(
        "--set",
        type=override,
        action="append",
        default=[],
        metavar="PLANNER.KEY=VALUE",
        help="a planner parameter, e.g. sa.num_reads=300 (repeatable)",
    )
    cmp.add_argument(
        "--out",
        type=Path,
        action="append",
        default=[],
        help="an output, its format by the suffix (repeatable): .html the missions side by "
        "side (one offline page), .json the figures and tours",
    )
    cmp.add_argument("--tiles", default=None, metavar="URL", help=TILES_HELP)
    _add_geo_options(cmp, report=False)


def _add_run_options(parser: Any) -> None:
    """``--seed`` and ``--time-limit``: how each planner runs."""
    parser.add_argument("--seed", type=seed_arg, default=None)
    parser.add_argument(
        "--time-limit",
        type=seconds_arg,
        default=None,
        help="the planner's wall-clock budget in seconds (default: the planner's own; "
        f"{GEO_TIME_LIMIT_S:g} s for a boundary file)",
    )


def _add_geo_options(parser: Any, *, report: bool) -> None:
    """The options of a boundary file: its grid, zones, start, drone and mission."""
    geo = parser.add_argument_group("boundary files (a field FILE.geojson etc.)")
    geo.add_argument(
        "--motion",
        choices=("paper", "stop-and-turn"),
        default=None,
        help=f"how the drone flies (default for a boundary file {GEO_MOTION}: it stops at every "
        "turn; for a drawn or generated field its own, paper: distance / speed)",
    )
    geo.add_argument(
        "--cell-width",
        type=length_arg,
        default=None,
        help="cell side in metres (default: the swath, else 5)",
    )
    geo.add_argument(
        "--angle",
        type=angle,
        default="auto",
        help="grid direction: 'auto' (along the field) or degrees counterclockwise from east",
    )
    geo.add_argument(
        "--swath",
        type=length_arg,
        default=None,
        help="spray width in metres, lane spacing and headland passes (default: the cell width)",
    )
    geo.add_argument(
        "--headland-passes",
        type=count_or_zero_arg,
        default=1,
        help="sprayed passes around the outline and every zone (default 1; 0: lanes only)",
    )
    geo.add_argument(
        "--holes",
        choices=("no-spray", "no-fly"),
        default="no-spray",
        help="the parcel's holes: flown over with the sprayer off (default) or never entered",
    )
    geo.add_argument(
        "--no-spray", type=Path, default=None, help="a boundary file of extra no-spray zones"
    )
    geo.add_argument(
        "--buffer",
        type=metres,
        default=0.0,
        help="keep the spray this many metres inside the outline (drift rules; default 0)",
    )
    geo.add_argument(
        "--start", type=lonlat_arg, default=None, help="the station as LON,LAT (default: a corner)"
    )
    geo.add_argument(
        "--allow-unreachable",
        action="store_true",
        help="plan what can be reached when no-fly zones cut parts off (listed in the report)",
    )
    if report:
        geo.add_argument(
            "--report", type=Path, default=None, help="write the mission's coverage report (JSON)"
        )
    geo.add_argument(
        "--margin", type=metres, default=1.0, help="no-fly safety margin, metres (default 1)"
    )
    geo.add_argument(
        "--no-fly", type=Path, default=None, help="a boundary file of extra no-fly zones"
    )
    geo.add_argument(
        "--feature",
        type=feature,
        default=None,
        help="which feature of a file with several: an index or PROPERTY=VALUE",
    )
    geo.add_argument(
        "--crs",
        type=crs_arg,
        default=None,
        help="the file's CRS if not lon/lat: EPSG:xxxx or 'planar'",
    )
    geo.add_argument(
        "--altitude", type=length_arg, default=3.0, help="flight altitude, m (default 3)"
    )
    geo.add_argument(
        "--firmware",
        choices=("ardupilot", "px4"),
        default="ardupilot",
        help="spray commands: DO_SPRAYER (ardupilot, default) or DO_SET_SERVO (px4)",
    )
    geo.add_argument("--servo-channel", type=count_arg, default=9, help="px4 spray servo")
    geo.add_argument("--servo-pwm-on", type=count_arg, default=1900, help="px4 PWM on")
    geo.add_argument("--servo-pwm-off", type=count_arg, default=1100, help="px4 PWM off")


def count_or_zero_arg(text: str) -> int:
    """A whole number >= 0."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return value


def lonlat_arg(text: str) -> tuple[float, float]:
    """``LON,LAT`` in degrees."""
    parts = text.split(",")
    try:
        lon, lat = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LON,LAT in degrees, got {text!r}") from None
    if not (math.isfinite(lon) and math.isfinite(lat) and -180 <= lon <= 180 and -90 <= lat <= 90):
        raise argparse.ArgumentTypeError(f"LON,LAT out of range: {text!r}")
    return lon, lat


def angle(text: str) -> float | str:
    """``auto`` or a finite angle in degrees."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected 'auto' or degrees, got {text!r}")
    return value


def metres(text: str) -> float:
    """A finite, non-negative number of metres."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number of metres, got {text!r}")
    return value


def feature(text: str) -> int | dict[str, Any]:
    """A feature index, or ``PROPERTY=VALUE`` to pick the feature with that property."""
    key, sep, raw = text.partition("=")
    if not sep:
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected a feature index or PROPERTY=VALUE, got {text!r}"
            ) from None
    try:
        value = json.loads(raw)
    except ValueError:
        value = raw
    return {key.strip(): value}


def crs_arg(text: str) -> str:
    """``planar``, or a CRS that pyproj knows (``EPSG:28992``, a PROJ string, WKT)."""
    text = text.strip()
    if text.lower() == "planar":
        return "planar"
    try:
        # pyproj is the geo extra (slow to load): imported only when --crs is given
        from pyproj import CRS
        from pyproj.exceptions import CRSError
    except ImportError:  # without the extra, reading the boundary file says what is missing
        return text
    try:
        CRS.from_user_input(text)
    except CRSError:
        raise argparse.ArgumentTypeError(
            f"unknown CRS {_shown(text)}: expected EPSG:xxxx (e.g. EPSG:28992) or 'planar'"
        ) from None
    return text
