"""Fuzzing ``agri-spray plan`` and ``agri-spray bench`` (issue 25): the CLI's contract.

Argument vectors are drawn by hypothesis (fixed seeds) from the real options of both commands
(``planners/cli/parser.py``), valid and invalid values mixed: unknown planners, bad sizes, bad
paths, bad ``--param``, huge seeds and ranges, stray tokens. Each runs in-process through
``planners.cli.main(argv)`` with a small time limit, and a few through the console script. The
contract checked on every one:

* the exit status is 0, 1 or 2 (130 only on Ctrl-C: ``tests/test_atomic.py``);
* on failure, one line on stderr (argparse's usage + error lines count as one message), and no
  traceback anywhere;
* exit 1 or 2 leaves no ``--out`` / ``--png`` / ``--report`` file behind (a file that was
  there keeps its bytes), and no temporary file is left in any folder.

The quick profile (CI) draws 120 ``plan`` and 80 ``bench`` vectors plus 20 console-script
calls. The deep profile (``-m slow``) draws ``AGRISPRAY_FUZZ_EXAMPLES`` (default 10,000) plan
vectors and a third as many bench vectors and prints the counts by exit status::

    AGRISPRAY_FUZZ_EXAMPLES=10000 python -m pytest -m slow -s tests/test_fuzz_cli.py
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest
from fuzz_tally import Tally, tallied
from hypothesis import HealthCheck, currently_in_test_context, event, given, settings
from hypothesis import strategies as st

from planners.cli import main

QUICK_PLAN_EXAMPLES = 120
QUICK_BENCH_EXAMPLES = 80
DEEP_EXAMPLES = int(os.environ.get("AGRISPRAY_FUZZ_EXAMPLES", "10000"))
REPO = Path(__file__).resolve().parents[1]
#: One argument vector running longer than this is a hang (a watchdog, not a speed goal).
HANG_S = 120.0
TALLY: Counter[str] = Counter()

# ---------------------------------------------------------------------------- the world
# ``{T}`` in a drawn token is the example's own temporary folder, made fresh for every example.
SQUARE = [[5.0, 52.0], [5.0005, 52.0], [5.0005, 52.0003], [5.0, 52.0003], [5.0, 52.0]]
ZONE = [[5.0002, 52.0001], [5.0003, 52.0001], [5.0003, 52.0002], [5.0002, 52.0002]]
HOLE = [[5.0002, 52.0001], [5.0002, 52.0002], [5.0003, 52.0002], [5.0003, 52.0001]]


def _collection(*geometries: dict[str, object], names: tuple[str, ...] = ()) -> str:
    feats = [
        {
            "type": "Feature",
            "properties": {"name": names[k] if k < len(names) else f"f{k}"},
            "geometry": g,
        }
        for k, g in enumerate(geometries)
    ]
    return json.dumps({"type": "FeatureCollection", "features": feats})


def _polygon(*rings: list[list[float]]) -> dict[str, object]:
    return {"type": "Polygon", "coordinates": [[*r, r[0]] if r[0] != r[-1] else r for r in rings]}


WORLD_FILES: dict[str, str | bytes] = {
    "ring.txt": "S..\n.#.\n...\n",
    "bad.txt": "S.?\n...\n",
    "empty.txt": "",
    "walled.txt": "S#.\n##.\n...\n",
    "nos.txt": "...\n...\n",
    "binary.txt": b"\xff\xfe\x00S..\n",
    "sq.geojson": _collection(_polygon(SQUARE), names=("sq",)),
    "holed.geojson": _collection(_polygon(SQUARE, HOLE), names=("holed",)),
    "two.geojson": _collection(_polygon(SQUARE), _polygon(ZONE), names=("big", "small")),
    "zone.geojson": _collection(_polygon(ZONE)),
    "line.geojson": _collection({"type": "LineString", "coordinates": SQUARE[:3]}),
    "planar.geojson": _collection(_polygon([[0, 0], [40, 0], [40, 30], [0, 30]])),
    "broken.geojson": '{"type": "FeatureCollection", "features": [',
    "bad.kml": "<kml><Placemark><Polygon>nonsense</Polygon></Placemark>",
    "old.json": "OLD\n",
    "old.png": "OLDPNG\n",
    "blocker": "x",
    "README.md": "top\n<!-- bench-table:start -->\n<!-- bench-table:end -->\nbottom\n",
    "docs/bench.md": "# b\n<!-- bench-results:start -->\n<!-- bench-results:end -->\n",
    "nomarkers.md": "no markers here\n",
}
LONG = "n" * 300


def _make_world(root: Path, seeded: Path | None) -> dict[Path, bytes]:
    """The example's files; returns every file's bytes, to compare after the run."""
    (root / "dir").mkdir()
    for name, content in WORLD_FILES.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content)
    if seeded is not None:
        shutil.copytree(seeded, root / "seeded")
    return {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}


# ----------------------------------------------------------------------- value pools
JUNK = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\0"), max_size=8)


def pool(valid: tuple[str, ...], invalid: tuple[str, ...] = ()) -> st.SearchStrategy[str]:
    """Mostly one of ``valid`` (70%), else one of ``invalid`` (20%) or any short text (10%)."""
    branches = [st.sampled_from(valid)] * 7 if valid else []
    branches += [st.sampled_from(invalid)] * 2 if invalid else []
    branches.append(JUNK)
    # sampled_from leans to its first entries when it shrinks: the valid ones come first
    return st.sampled_from(branches).flatmap(lambda branch: branch)


def sometimes(chance: float) -> st.SearchStrategy[bool]:
    """True with about this chance (in steps of 5%)."""
    yes = round(20 * chance)
    likely, unlikely = (True, False) if yes >= 10 else (False, True)
    # the likelier answer first: sampled_from leans to its first entry
    return st.sampled_from([likely] * max(yes, 20 - yes) + [unlikely] * min(yes, 20 - yes))


SMALL_SECONDS = ("0.05", "0.1", "0.3")
BAD_NUMBERS = ("0", "-1", "nan", "inf", "-inf", "abc", "", "1e400", "1,5", "0x10", "-0")
SECONDS = pool((*SMALL_SECONDS, "1e-6"), BAD_NUMBERS)
LENGTHS = pool(("1", "2", "5", "10", "0.5", "3.3"), ("1e-9", "1e9", "1e300", *BAD_NUMBERS))
COUNTS = pool(("1", "2", "9", "16", "1100", "1900"), ("17", "65536", "1.5", *BAD_NUMBERS))
FIELDS = pool(
    ("1x1", "1x2", "2x1", "2x2", "3x3", "2x5", "4x4", "5x3", "6x6", "orchard-5x5", "track-5x6",
     "{T}/ring.txt", "{T}/sq.geojson", "{T}/sq.geojson", "{T}/holed.geojson", "{T}/two.geojson",
     "12x12", "30x30", "barn-7x7", "{T}/planar.geojson"),
    ("6x", "x6", "0x3", "3x0", "-2x2", "3x3x3", "1e3x2", " ", "", "99999x99999", "2001x2001",
     "{T}/bad.txt", "{T}/empty.txt", "{T}/missing.txt", "{T}/dir", "{T}/broken.geojson",
     "{T}/missing.geojson", "{T}/bad.kml", "{T}/walled.txt", "{T}/nos.txt", "{T}/binary.txt",
     "{T}/line.geojson", "{T}/zone.kml", "moon", "paper", "{T}/blocker", "{T}/old.json"),
)  # fmt: skip
PLANNERS_CHEAP = ("greedy", "serpentine", "sa-quick", "ga-quick", "qubo", "rl")
PLANNERS = pool(
    (*PLANNERS_CHEAP, *PLANNERS_CHEAP, "sa", "ga", "qubo-paper-penalty", "exact", "lkh",
     "fast-tsp", "ortools", "pyvrp", "serpentine-best", "qubo-ls", "ga-scale", "ga-pygad"),
    ("qubo-ae", "nope", "SA", " greedy", "greedy,sa", ""),
)  # fmt: skip
SEEDS = pool(
    ("0", "1", "42", "4294967296", "9223372036854775807", "1_000", " 7 "),
    ("9223372036854775808", "1" + "0" * 30, "9" * 5000, "-1", "1.5", "abc", "", "0x10"),
)
PARAM_KEYS = ("backend", "penalty", "num_replicas", "repair", "max_targets", "fast_path",
              "decompose", "polish", "num_reads", "num_sweeps", "beta_range", "sampler",
              "population", "parents", "mutation_probability", "generations", "operators",
              "mutation", "keep_elitism", "parent_selection", "candidates", "local_passes",
              "weights", "device", "threads", "crop", "orientation", "dp_max_targets", "scale",
              "num_workers", "runs", "method", "solution_limit", "time_limit_s", "seed", "foo",
              " ", "max_arcs", "matrix_max_targets", "reserve_s")  # fmt: skip
PARAM_VALUES = pool(
    ("1", "2", "3", "10", "0.5", "true", "false", "null", '"x"', "local", "paper", "cpu", "rows"),
    ("0", "-1", "1e-9", "1e30", "x", "[1]", "[]", "{}", '{"a": 1}', "NaN", "1e999", "",
     "amplify-ae", "cuda", "{T}/ring.txt", "{T}/missing.zip", "[0.1, 10]", "100000"),
)  # fmt: skip
PARAMS = st.one_of(
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from(PARAM_KEYS), PARAM_VALUES),
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from(PARAM_KEYS), PARAM_VALUES),
    pool(("=1", "noequals", "==", "a==b", "=")),
)
OUTS = pool(
    ("{T}/t.json", "{T}/out/tour.json", "{T}/old.json", "{T}/m.plan", "{T}/m.waypoints",
     "{T}/m.kml", "{T}/m.geojson", "{T}/t.txt", "{T}/noext", "{T}/sub/deeper/x.json", "rel.json"),
    ("{T}/blocker/t.json", "{T}/dir", "{T}", "", "{T}/" + LONG + ".json", "{T}/ring.txt",
     "{T}/sq.geojson", "{T}/t.png", "{T}/r.json", "/proc/version"),
)  # fmt: skip
PNGS = pool(
    ("{T}/t.png", "{T}/old.png", "{T}/pics/t.png", "{T}/t.jpg", "{T}/t.pdf"),
    ("{T}/blocker/x.png", "{T}/dir", "", "{T}/t.json", "{T}/" + LONG + ".png", "{T}/ring.txt"),
)  # fmt: skip
REPORTS = pool(
    ("{T}/r.json", "{T}/old.json", "{T}/r.txt"),
    ("{T}/blocker/r.json", "{T}/dir", "", "{T}/t.json", "{T}/sq.geojson"),
)
ZONES = pool(
    ("{T}/zone.geojson", "{T}/zone.geojson", "{T}/two.geojson"),
    ("{T}/sq.geojson", "{T}/missing.geojson", "{T}/broken.geojson", "{T}/ring.txt", "{T}/dir"),
)
STRAYS = pool((), ("--bogus", "-x", "extra", "--", "--field", "--out", "--seed", "-h", "--pl"))

PLAN_VALUED: dict[str, st.SearchStrategy[str]] = {
    "--planner": PLANNERS,
    "--seed": SEEDS,
    "--time-limit": SECONDS,
    "--param": PARAMS,
    "--out": OUTS,
    "--png": PNGS,
}
GEO_VALUED: dict[str, st.SearchStrategy[str]] = {
    "--report": REPORTS,
    "--motion": pool(("paper", "stop-and-turn"), ("warp", "")),
    "--cell-width": LENGTHS,
    "--angle": pool(("auto", "AUTO", "0", "45", "90", "-30", "720.5"), ("1e300", *BAD_NUMBERS)),
    "--swath": LENGTHS,
    "--headland-passes": pool(("0", "1", "2", "3"), ("1000", *BAD_NUMBERS)),
    "--holes": pool(("no-spray", "no-fly"), ("maybe",)),
    "--no-spray": ZONES,
    "--no-fly": ZONES,
    "--buffer": pool(("0", "0.5", "2"), ("1e9", *BAD_NUMBERS)),
    "--margin": pool(("0", "0.5", "2"), ("1e9", *BAD_NUMBERS)),
    "--start": pool(
        ("5.0001,52.0001", "5.0004,52.0002", "5,52"),
        ("0,0", "200,0", "5,95", "nan,nan", "1,2,3", "5.0001;52", "inf,0"),
    ),
    "--feature": pool(("0", "1", "name=sq", "name=small"), ("-1", "99", "name=none", "=", "1.5")),
    "--crs": pool(
        ("EPSG:4326", "planar", "OGC:CRS84"),
        ("EPSG:3857", "EPSG:28992", "garbage", "EPSG:99999", "+proj=utm +zone=31", "EPSG:", ""),
    ),
    "--altitude": pool(("3", "0.5", "120"), ("1e6", *BAD_NUMBERS)),
    "--firmware": pool(("ardupilot", "px4"), ("dji",)),
    "--servo-channel": COUNTS,
    "--servo-pwm-on": COUNTS,
    "--servo-pwm-off": COUNTS,
}
PLAN_FLAGS = ("--no-reference", "--reference", "--allow-unreachable")


@st.composite
def plan_argv(draw: st.DrawFn) -> list[str]:
    """A ``plan`` argument vector: a field (mostly), options and flags, stray tokens rarely.

    The geo options come mostly with a boundary file (any of them with any field, rarely).
    """
    # the budget comes first: a drawn --time-limit (valid or not) comes later and wins
    argv = ["plan", "--time-limit", draw(st.sampled_from(SMALL_SECONDS))]
    field = draw(FIELDS) if draw(sometimes(0.95)) else None
    if field is not None:
        argv += ["--field", field]
    if draw(sometimes(0.75)):
        argv.append("--no-reference")
    names = draw(st.lists(st.sampled_from(sorted(PLAN_VALUED)), max_size=4))
    geo = (field or "").endswith((".geojson", ".kml"))
    if draw(sometimes(0.9 if geo else 0.1)):
        names += draw(st.lists(st.sampled_from(sorted(GEO_VALUED)), min_size=1, max_size=4))
    for name in names:
        argv += [name, draw(PLAN_VALUED[name] if name in PLAN_VALUED else GEO_VALUED[name])]
    argv += draw(st.lists(st.sampled_from(PLAN_FLAGS), max_size=2))
    if draw(sometimes(0.05)):
        argv.insert(draw(st.integers(1, len(argv))), draw(STRAYS))
    return argv


BENCH_SEEDS = (("0", "0,1", "1,5-7", "2-2", " 3 "),
               ("1-1000000000", "0-" + "9" * 20, "5-1", "-1", "1--2", "a,b", "", "  ", ",",
                "1e3", "0x10", "3-", "-", "0-10000"))  # fmt: skip
BENCH_COMMON: dict[str, st.SearchStrategy[str]] = {
    "--run-name": pool(("r", "quick", "paper", "my run"), ("..", ".", "a/b", "", LONG, "x\\y")),
    "--results": pool(
        ("{T}/res", "res", "{T}/seeded", "{T}/new/deep"),
        ("{T}/blocker", "{T}/blocker/sub", "{T}/dir/../blocker", "", "{T}/" + LONG),
    ),
    "--workers": pool(("1", "2"), ("100000", *BAD_NUMBERS)),
    "--motion": pool(("paper", "stop-and-turn", "paper,stop-and-turn"), ("warp", ",", "")),
    "--time-limit": SECONDS,
    "--reference-time-limit": SECONDS,
    "--exact-time-limit": SECONDS,
    "--set": pool(
        ("sa-quick.num_reads=5", 'serpentine.orientation="rows"', "greedy.foo=1"),
        (
            "nope.x=1",
            "sa-quick.num_reads=0",
            "sa.",
            ".x=1",
            "sa.=1",
            "noequals",
            "serpentine.orientation=1",
            "greedy.=2",
        ),
    ),
    "--readme": pool(("{T}/README.md",), ("{T}/nomarkers.md", "{T}/missing.md", "{T}/dir")),
}
BENCH_DRY: dict[str, st.SearchStrategy[str]] = {
    **BENCH_COMMON,
    "--planners": st.lists(PLANNERS, min_size=1, max_size=3).map(",".join),
    "--instances": st.lists(
        pool(
            ("3x3", "1x2", "paper", "irregular", "{T}/ring.txt", "orchard-5x5", "scale-20",
             "missions-20", "rect-50x50", "6x6"),
            ("6x", "moon", "{T}/bad.txt", "", "99999x99999", "{T}/missing.txt", "{T}/dir"),
        ),
        min_size=1,
        max_size=3,
    ).map(",".join),
    "--seeds": pool(BENCH_SEEDS[0] + ("25-29", "0-99"), BENCH_SEEDS[1]),
    "--executor": pool(("serial", "process", "ray"), ("threads",)),
    "--address": pool(("127.0.0.1:1", "auto"), ("",)),
}  # fmt: skip
BENCH_REAL: dict[str, st.SearchStrategy[str]] = {
    **BENCH_COMMON,
    "--planners": st.lists(
        pool(("greedy", "serpentine", "sa-quick"), ("nope", "")), min_size=1, max_size=2
    ).map(",".join),
    "--instances": st.lists(
        pool(("1x2", "3x3", "2x2", "{T}/ring.txt"), ("6x", "moon", "{T}/bad.txt")),
        min_size=1,
        max_size=2,
    ).map(",".join),
    "--seeds": pool(*BENCH_SEEDS),
    "--executor": pool(("serial",), ("threads",)),
}
BENCH_FLAGS = ("--quick", "--no-progress", "--update-readme")


@st.composite
def bench_argv(draw: st.DrawFn) -> list[str]:
    """A ``bench`` argument vector: a dry run, a redraw, or a tiny real run (serial, 1 seed)."""
    mode = draw(st.sampled_from(("dry", "real", "figures", "dry")))
    argv = ["bench", "--results", "{T}/seeded" if mode == "figures" else "{T}/res"]
    if mode == "real":
        argv += ["--executor", "serial", "--planners", "greedy", "--instances", "1x2"]
        argv += ["--seeds", "0", "--time-limit", "0.1", "--exact-time-limit", "1"]
        argv += ["--reference-time-limit", "1", "--no-progress"]
    valued = BENCH_REAL if mode == "real" else BENCH_DRY
    for name in draw(st.lists(st.sampled_from(sorted(valued)), max_size=5)):
        argv += [name, draw(valued[name])]
    argv += draw(st.lists(st.sampled_from(BENCH_FLAGS), max_size=2))
    if mode == "dry":
        argv.append("--dry-run")
    elif mode == "figures":
        argv.append("--figures-only")
    if "--update-readme" in argv and "--readme" not in argv:
        argv += ["--readme", "{T}/README.md"]  # never the project's own README
    if draw(sometimes(0.05)):
        argv.insert(draw(st.integers(1, len(argv))), draw(STRAYS))
    return argv


# ------------------------------------------------------------------------- the contract
ARGPARSE_ERROR = re.compile(r"^agri-spray( (plan|bench))?: error: ")


def check_stderr(rc: int, err: str, *, progress: bool = False) -> None:
    """No traceback; a failure says one line (argparse: usage lines, then its error line).

    ``progress``: a real bench run may have printed progress lines before its error.
    """
    assert "Traceback" not in err, err
    assert "internal error" not in err, err  # the safety net caught what a fix should handle
    if rc == 0:
        return
    lines = err.rstrip("\n").split("\n")
    assert lines != [""], "a failure must say why on stderr"
    if lines[0].startswith("usage: "):
        assert ARGPARSE_ERROR.match(lines[-1]), err
        assert all(line.startswith(("usage: ", " ")) for line in lines[:-1]), err
        return
    if progress:
        lines = [line for line in lines if line.startswith("agri-spray")]
        assert lines and err.rstrip("\n").endswith(lines[-1]), err
    assert len(lines) == 1 and lines[0].startswith("agri-spray"), err


def outputs_of(argv: list[str]) -> list[Path]:
    """The paths given to ``--out``, ``--png`` and ``--report`` (as argparse would read them)."""
    out = []
    for k, token in enumerate(argv[:-1]):
        if token in ("--out", "--png", "--report") and argv[k + 1]:
            out.append(Path(argv[k + 1]))
    return out


def snapshot(root: Path, paths: list[Path]) -> dict[Path, bytes | None]:
    """Each path's bytes (None: no file there), relative paths taken from ``root``."""
    out: dict[Path, bytes | None] = {}
    for path in paths:
        target = path if path.is_absolute() else root / path
        try:
            out[target] = target.read_bytes() if target.is_file() else None
        except (OSError, ValueError):
            out[target] = None
    return out


def check_files(
    root: Path, before: dict[Path, bytes], rc: int, outputs: dict[Path, bytes | None]
) -> None:
    """No temporary file anywhere; on failure, no output file made and none changed."""
    leftovers = [p for p in root.rglob(".*") if p.name != ".hypothesis"]
    assert not leftovers, f"temporary files left behind: {leftovers}"
    if rc == 0:
        return
    for target, old in outputs.items():
        with contextlib.suppress(OSError, ValueError):
            now = target.read_bytes() if target.is_file() else None
            assert now == old, f"{target} was written by a failed run"
    for path, data in before.items():
        if path.is_file():
            assert path.read_bytes() == data, f"{path} changed by a failed run"


def run_in_process(argv: list[str]) -> tuple[int, str, str]:
    """``main(argv)`` with stdout and stderr captured; argparse's exits become the status."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    return rc, out.getvalue(), err.getvalue()


@contextlib.contextmanager
def example_world(seeded: Path | None) -> Iterator[tuple[Path, dict[Path, bytes]]]:
    """A fresh folder with the world's files, the working directory while the example runs."""
    with tempfile.TemporaryDirectory(prefix="fuzz-cli-") as tmp:
        root = Path(tmp).resolve()
        before = _make_world(root, seeded)
        with contextlib.chdir(root):
            yield root, before


def _fill(argv: list[str], root: Path) -> list[str]:
    return [a.replace("{T}", str(root)) for a in argv]


def _count(what: str) -> None:
    TALLY[what] += 1
    if currently_in_test_context():
        event(what)


def check_plan(argv: list[str], seeded: Path | None) -> str:
    """Run one ``plan`` vector in-process and check the contract."""
    with example_world(seeded) as (root, before):
        argv = _fill(argv, root)
        outputs = snapshot(root, outputs_of(argv))
        rc, _out, err = run_in_process(argv)
        assert rc in (0, 1, 2), (argv, rc, err)
        check_stderr(rc, err)
        check_files(root, before, rc, outputs)
    _count(f"plan exit {rc}")
    return f"exit {rc}"


def check_bench(argv: list[str], seeded: Path | None) -> str:
    """Run one ``bench`` vector in-process and check the contract."""
    readme = (REPO / "README.md").read_bytes()
    with example_world(seeded) as (root, before):
        argv = _fill(argv, root)
        rc, _out, err = run_in_process(argv)
        assert rc in (0, 1, 2), (argv, rc, err)
        real = "--dry-run" not in argv and "--figures-only" not in argv
        check_stderr(rc, err, progress=real)
        check_files(root, before, rc, {})
        if rc == 0 and real:
            run_dir = next(iter((root / "res").glob("*/rows.jsonl")), None)
            if run_dir is not None:  # every row a whole JSON line
                for line in run_dir.read_text().splitlines():
                    json.loads(line)
    assert (REPO / "README.md").read_bytes() == readme
    _count(f"bench exit {rc}")
    return f"exit {rc}"


@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny run (``--results SEEDED``) for ``--figures-only`` to redraw."""
    root = tmp_path_factory.mktemp("seeded")
    argv = ["bench", "--results", str(root), "--executor", "serial", "--planners", "greedy"]
    argv += ["--instances", "1x2", "--seeds", "0", "--no-progress"]
    rc, _out, err = run_in_process(argv)
    assert rc == 0, err
    return root


@pytest.fixture(scope="module", autouse=True)
def _offline_and_counted(request: pytest.FixtureRequest) -> Iterator[None]:
    """No Amplify token (qubo-ae must never reach the cloud); the tally printed at the end."""
    with pytest.MonkeyPatch.context() as patch:
        patch.delenv("AMPLIFY_TOKEN", raising=False)
        yield
    reporter = request.config.pluginmanager.get_plugin("terminalreporter")
    capture = request.config.pluginmanager.get_plugin("capturemanager")
    if reporter is not None and capture is not None and TALLY:
        counts = ", ".join(f"{k}: {v}" for k, v in sorted(TALLY.items()))
        with capture.global_and_fixture_disabled():
            reporter.write_line(f"\nfuzz counts ({sum(TALLY.values())} argv): {counts}")


@pytest.fixture(scope="module", autouse=True)
def _kernels_compiled(_offline_and_counted: None) -> None:
    """Each planner run once on a tiny field before any watchdog: a numba planner compiles its
    kernels on first use (over a minute on a busy machine on a fresh checkout), not a hang."""
    for name in sorted({*PLANNERS_CHEAP, "sa", "ga", "qubo-paper-penalty", "qubo-ls", "ga-scale"}):
        argv = ["plan", "--field", "3x3", "--planner", name, "--time-limit", "0.1"]
        run_in_process([*argv, "--no-reference"])


@pytest.fixture
def tally(request: pytest.FixtureRequest) -> Iterator[Tally]:
    """The counts of one fuzz test (``test_<command>_fuzz_<depth>``; :mod:`fuzz_tally`).

    A run past :data:`HANG_S` is a hang; an exit status other than 0, 1 or 2, a traceback, a
    second line on stderr or a file left behind is a wrong outcome.
    """
    command, _, depth = request.node.originalname.removeprefix("test_").partition("_fuzz_")
    with tallied(f"cli {command}", depth, HANG_S) as counts:
        yield counts


def _profile(examples: int) -> settings:
    return settings(
        max_examples=examples,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[
            HealthCheck.too_slow,
            HealthCheck.data_too_large,
            HealthCheck.function_scoped_fixture,  # the tally: one a test, not an example
        ],
    )


@_profile(QUICK_PLAN_EXAMPLES)
@given(argv=plan_argv())
def test_plan_fuzz_quick(tally: Tally, argv: list[str], seeded: Path) -> None:
    tally.run(lambda: check_plan(argv, None))


@_profile(QUICK_BENCH_EXAMPLES)
@given(argv=bench_argv())
def test_bench_fuzz_quick(tally: Tally, argv: list[str], seeded: Path) -> None:
    tally.run(lambda: check_bench(argv, seeded))


@pytest.mark.slow
@_profile(DEEP_EXAMPLES)
@given(argv=plan_argv())
def test_plan_fuzz_deep(tally: Tally, argv: list[str], seeded: Path) -> None:
    tally.run(lambda: check_plan(argv, None))


@pytest.mark.slow
@_profile(max(1, DEEP_EXAMPLES // 3))
@given(argv=bench_argv())
def test_bench_fuzz_deep(tally: Tally, argv: list[str], seeded: Path) -> None:
    tally.run(lambda: check_bench(argv, seeded))


# ------------------------------------------------------------- the console script itself
def agri_spray() -> list[str]:
    """The console script beside this Python, else ``python -m planners.cli``."""
    script = Path(sys.executable).with_name("agri-spray")
    return [str(script)] if script.exists() else [sys.executable, "-m", "planners.cli"]


def run_console(argv: list[str], root: Path) -> tuple[int, str, str]:
    """``agri-spray ARGV`` in a child process (this checkout's code), in ``root``."""
    env = {k: v for k, v in os.environ.items() if k != "AMPLIFY_TOKEN"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    done = subprocess.run(
        [*agri_spray(), *argv], capture_output=True, text=True, cwd=root, env=env, timeout=300
    )
    return done.returncode, done.stdout, done.stderr


#: The issue's four commands and others, each with its status and a piece of its message.
CONSOLE_CASES = [
    (["plan", "--field", "1x1", "--planner", "greedy"], 0, "gap: +0.00%"),
    (
        ["plan", "--field", "3x3", "--planner", "greedy", "--param", "foo=1"],
        2,
        "no parameter 'foo'",
    ),
    (["plan", "--field", "{T}/sq.geojson", "--crs", "garbage"], 2, "unknown CRS 'garbage'"),
    (["bench", "--dry-run", "--seeds", "1-1000000000"], 2, "too many seeds"),
    (["plan", "--field", "3x3", "--seed", "9" * 30], 2, "seed out of range"),
    (["plan", "--field", "{T}/two.geojson", "--planner", "greedy"], 2, "feature=1: Polygon"),
    (["plan", "--field", "3x3", "--planner", "greedy", "--out", "{T}/dir"], 2, "is a folder"),
    (
        [
            "plan",
            "--field",
            "3x3",
            "--planner",
            "greedy",
            "--out",
            "{T}/t.json",
            "--png",
            "{T}/t.json",
        ],
        2,
        "the same file as --out",
    ),
    (
        ["plan", "--field", "{T}/ring.txt", "--planner", "greedy", "--out", "{T}/ring.txt"],
        2,
        "that is the --field input",
    ),
    (["plan", "--field", "3x3", "--out", "{T}/blocker/t.json"], 2, "cannot write"),
    (["plan", "--planner", "greedy"], 2, "required: --field"),
    (["bench", "--figures-only", "--results", "{T}/nothing"], 2, "no results file"),
    (["bench", "--dry-run", "--planners", "nope"], 2, "unknown planner 'nope'"),
    (["--help"], 0, ""),
    # the deep run's finding: a stray argument with a line break made argparse's error two lines
    (["plan", "\n0", "--field", "1x1", "--no-reference"], 2, "unrecognized arguments: \\n0"),
]


@pytest.mark.parametrize(("argv", "status", "says"), CONSOLE_CASES)
def test_console_script_cases(argv: list[str], status: int, says: str) -> None:
    with example_world(None) as (root, before):
        argv = _fill(argv, root)
        outputs = snapshot(root, outputs_of(argv))
        rc, out, err = run_console(argv, root)
        assert rc == status, err
        assert says in (err if status else out), err
        check_stderr(rc, err)
        check_files(root, before, rc, outputs)


@settings(max_examples=6, derandomize=True, database=None, deadline=None)
@given(argv=st.one_of(plan_argv(), bench_argv()))
def test_console_script_fuzz(argv: list[str], seeded: Path) -> None:
    with example_world(seeded) as (root, before):
        argv = _fill(argv, root)
        outputs = snapshot(root, outputs_of(argv))
        rc, _out, err = run_console(argv, root)
        assert rc in (0, 1, 2), (argv, rc, err)
        real = argv[0] == "bench" and not {"--dry-run", "--figures-only"} & set(argv)
        check_stderr(rc, err, progress=real)
        check_files(root, before, rc, outputs)
    _count(f"console exit {rc}")
