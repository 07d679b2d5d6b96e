"""Outputs are never half-written (issue 25): the one atomic writer under injected faults.

Every file the project writes goes through :mod:`agri_gym.files` (the last test checks the
source for writes that do not). The faults: the write raising part-way (the file object's
``write``, ``os.write``, ``fsync``, the rename), the disk full (``RLIMIT_FSIZE`` in a child
process; a tiny tmpfs where mounting is allowed), the writer killed with SIGKILL mid-write, and
Ctrl-C during ``agri-spray plan`` and ``agri-spray bench``. After each: the old file is intact
or no file appeared, never a partial one, and no temporary file is left after an exception.
"""

from __future__ import annotations

import ast
import errno
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest
from conftest import sigint_as_from_a_terminal

from agri_gym import Field
from agri_gym import files as atomic
from agri_gym.env.render import plot_tour
from agri_gym.files import (
    append_line,
    atomic_output,
    atomic_outputs,
    atomic_write_bytes,
    atomic_write_text,
    probe_output,
)
from planners.bench.io import JsonlLog, read_jsonl
from planners.cli import main

REPO = Path(__file__).resolve().parents[1]
OLD = b"the old file, whole\n"
ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p),
    "PYTHONUNBUFFERED": "1",
}
ENV.pop("AMPLIFY_TOKEN", None)


def agri_spray() -> list[str]:
    """The console script beside this Python, else ``python -m planners.cli``."""
    script = Path(sys.executable).with_name("agri-spray")
    return [str(script)] if script.exists() else [sys.executable, "-m", "planners.cli"]


def leftovers(folder: Path) -> list[Path]:
    """Temporary files (``.NAME.*``) under ``folder``."""
    return sorted(p for p in folder.rglob(".*") if p.is_file())


class FaultyFile:
    """A file whose ``write`` takes ``budget`` bytes, then fails like a full disk."""

    def __init__(self, fh: Any, budget: int) -> None:
        self.fh, self.left = fh, budget

    def write(self, data: bytes) -> int:
        n = min(len(data), self.left)
        self.fh.write(data[:n])
        self.left -= n
        if n < len(data):
            self.fh.flush()  # the part written really is on the disk
            raise OSError(errno.ENOSPC, "No space left on device (injected)")
        return n

    def __enter__(self) -> FaultyFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.fh.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.fh, name)


def fail_writes_after(monkeypatch: pytest.MonkeyPatch, budget: int) -> None:
    """Make :mod:`agri_gym.files`' writes fail after ``budget`` bytes of each file."""

    def faulty_open(path: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
        fh = open(path, mode, *args, **kwargs)  # noqa: SIM115
        return FaultyFile(fh, budget) if "w" in mode else fh

    monkeypatch.setattr(atomic, "open", faulty_open, raising=False)


# ------------------------------------------------------------------- the writer itself
@pytest.mark.parametrize("budget", [0, 1, 4096, 99_999])
@pytest.mark.parametrize("had_old", [True, False])
def test_a_write_failing_part_way_leaves_the_old_file_or_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, budget: int, had_old: bool
) -> None:
    target = tmp_path / "mission.plan"
    if had_old:
        target.write_bytes(OLD)
    fail_writes_after(monkeypatch, budget)
    with pytest.raises(OSError, match="injected"):
        atomic_write_bytes(target, b"x" * 100_000)
    assert (target.read_bytes() == OLD) if had_old else not target.exists()
    assert leftovers(tmp_path) == []


@pytest.mark.parametrize("error", [ValueError("bad"), KeyboardInterrupt()])
def test_an_error_inside_the_block_leaves_the_old_file(
    tmp_path: Path, error: BaseException
) -> None:
    target = tmp_path / "fig.png"
    target.write_bytes(OLD)
    with pytest.raises(type(error)), atomic_output(target) as tmp:
        tmp.write_bytes(b"half a picture")
        raise error
    assert target.read_bytes() == OLD and leftovers(tmp_path) == []


@pytest.mark.parametrize("step", ["fsync", "replace"])
def test_fsync_or_rename_failing_leaves_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, step: str
) -> None:
    target = tmp_path / "summary.json"
    target.write_bytes(OLD)

    def broken(*args: Any) -> None:
        raise OSError(errno.EIO, f"{step} failed (injected)")

    monkeypatch.setattr(atomic.os, step, broken)
    with pytest.raises(OSError, match="injected"):
        atomic_write_text(target, "new")
    monkeypatch.undo()
    assert target.read_bytes() == OLD and leftovers(tmp_path) == []


def test_several_files_are_written_all_or_none(tmp_path: Path) -> None:
    a, b = tmp_path / "tour.json", tmp_path / "tour.png"
    a.write_bytes(OLD)
    with pytest.raises(RuntimeError), atomic_outputs([a, b], suffixes=[None, ".png"]) as tmps:
        atomic_write_text(tmps[0], "new tour")
        raise RuntimeError("the picture failed")
    assert a.read_bytes() == OLD and not b.exists() and leftovers(tmp_path) == []
    with atomic_outputs([a, b]) as tmps:
        atomic_write_text(tmps[0], "new tour")
        atomic_write_text(tmps[1], "new picture")
    assert a.read_text() == "new tour" and b.read_text() == "new picture"
    assert oct(a.stat().st_mode & 0o777) == "0o644" and leftovers(tmp_path) == []
    with pytest.raises(ValueError, match="suffixes"), atomic_outputs([a], suffixes=[]):
        pass


def test_probe_output_leaves_nothing_and_refuses_what_cannot_be_made(tmp_path: Path) -> None:
    probe_output(tmp_path / "t.json")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(OSError):
        probe_output(tmp_path / ("n" * 300 + ".json"))  # longer than a file name may be
    with pytest.raises(OSError):
        probe_output(tmp_path / "missing" / "t.json")
    assert list(tmp_path.iterdir()) == []


def test_a_torn_log_line_is_dropped_on_the_next_open(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log_path = tmp_path / "rows.jsonl"
    log = JsonlLog(log_path)
    log.append({"key": "a"})
    real_write = os.write

    def half_write(fd: int, data: Any) -> int:
        real_write(fd, bytes(data)[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device (injected)")

    monkeypatch.setattr(atomic.os, "write", half_write)
    with pytest.raises(OSError, match="injected"):
        log.append({"key": "b", "pad": "x" * 100})
    monkeypatch.undo()
    assert not log_path.read_bytes().endswith(b"\n")  # the torn half row is on disk
    again = JsonlLog(log_path)  # ... and dropped: the file ends with the last whole row
    assert again.records == [{"key": "a"}] and read_jsonl(log_path)[0] == [{"key": "a"}]
    assert log_path.read_bytes() == b'{"key": "a"}\n'
    append_line(log_path, '{"key": "c"}')
    assert [r["key"] for r in JsonlLog(log_path).records] == ["a", "c"]


# --------------------------------------------------------------- the project's writers
def _geo_field(tmp_path: Path) -> Field:
    pytest.importorskip("shapely")
    pytest.importorskip("pyproj")
    from agri_gym.geo import read_field

    ring = [[5.0, 52.0], [5.0005, 52.0], [5.0005, 52.0003], [5.0, 52.0003], [5.0, 52.0]]
    polygon = {"type": "Polygon", "coordinates": [ring]}
    doc = {"type": "Feature", "properties": {}, "geometry": polygon}
    src = tmp_path / "src" / "field.geojson"
    src.parent.mkdir()
    src.write_text(json.dumps(doc))
    return read_field(src, 5.0)


@pytest.mark.parametrize("suffix", [".plan", ".waypoints", ".kml", ".geojson"])
def test_a_mission_write_failing_part_way_keeps_the_old_mission(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, suffix: str
) -> None:
    import planners
    from agri_gym.geo import write_mission

    fld = _geo_field(tmp_path)
    tour = planners.make("greedy").plan(fld, seed=0).tour
    out = tmp_path / "out" / f"mission{suffix}"
    out.parent.mkdir()
    out.write_bytes(OLD)
    fail_writes_after(monkeypatch, 64)
    with pytest.raises(OSError, match="injected"):
        write_mission(fld, tour, out)
    monkeypatch.undo()
    assert out.read_bytes() == OLD and leftovers(tmp_path) == []
    write_mission(fld, tour, out)
    assert out.read_bytes() != OLD and leftovers(tmp_path) == []


def _savefig_fails_half_way(monkeypatch: pytest.MonkeyPatch) -> None:
    """matplotlib's ``savefig`` writes half a PNG to the path it is given, then fails."""
    from matplotlib.figure import Figure

    def half_savefig(self: Any, fname: Any, *args: Any, **kwargs: Any) -> None:
        Path(fname).write_bytes(b"\x89PNG half a picture")
        raise OSError(errno.ENOSPC, "No space left on device (injected)")

    monkeypatch.setattr(Figure, "savefig", half_savefig)


def test_a_picture_failing_half_way_keeps_the_old_picture(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    png = tmp_path / "tour.png"
    png.write_bytes(OLD)
    _savefig_fails_half_way(monkeypatch)
    with pytest.raises(OSError, match="injected"):
        plot_tour(Field.rectangle(3, 3), list(range(9)), png)
    assert png.read_bytes() == OLD and leftovers(tmp_path) == []


def test_plan_writes_its_outputs_all_or_none(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    tour_json, png = tmp_path / "tour.json", tmp_path / "tour.png"
    tour_json.write_bytes(OLD)
    argv = ["plan", "--field", "3x3", "--planner", "greedy", "--no-reference"]
    argv += ["--out", str(tour_json), "--png", str(png)]
    _savefig_fails_half_way(monkeypatch)
    assert main(argv) == 2  # the tour JSON was ready; the picture failed: neither is written
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and "Traceback" not in err
    assert tour_json.read_bytes() == OLD and not png.exists() and leftovers(tmp_path) == []
    monkeypatch.undo()
    assert main(argv) == 0
    assert json.loads(tour_json.read_text())["valid"] is True and png.read_bytes()[:4] == b"\x89PNG"


BENCH = ["bench", "--planners", "greedy", "--instances", "1x2", "--executor", "serial"]
BENCH += ["--no-progress"]


def test_bench_failing_to_write_its_table_keeps_rows_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [*BENCH, "--results", str(tmp_path)]
    assert main([*argv, "--seeds", "0"]) == 0
    run = tmp_path / "paper"
    old = {name: (run / name).read_bytes() for name in ("rows.csv", "summary.json", "table.md")}
    capsys.readouterr()
    fail_writes_after(monkeypatch, 10)
    assert main([*argv, "--seeds", "0,1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "No space left on device" in err[-1] and not any("Traceback" in e for e in err)
    assert {n: (run / n).read_bytes() for n in old} == old and leftovers(tmp_path) == []
    assert len(read_jsonl(run / "rows.jsonl")[0]) == 2  # both rows, whole
    monkeypatch.undo()
    assert main([*argv, "--seeds", "0,1"]) == 0
    assert "0 new rows, 2 resumed" in capsys.readouterr().out


# ----------------------------------------------------------------------- a full disk
def _child(code: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=ENV,
    )


FSIZE = """
    import resource, signal, sys
    {imports}
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
    resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
"""


@pytest.mark.skipif(not hasattr(signal, "SIGXFSZ"), reason="RLIMIT_FSIZE is POSIX")
def test_a_full_disk_rlimit_leaves_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "rows.csv"
    target.write_bytes(OLD)
    code = FSIZE.format(imports="from agri_gym.files import atomic_write_bytes", limit=65536)
    code += """
    try:
        atomic_write_bytes(sys.argv[1], b"y" * 1_000_000)
    except OSError as exc:
        print(exc.strerror)
        sys.exit(3)
    """
    done = _child(code, str(target))
    assert done.returncode == 3 and "File too large" in done.stdout, done.stderr
    assert target.read_bytes() == OLD and leftovers(tmp_path) == []


@pytest.mark.skipif(not hasattr(signal, "SIGXFSZ"), reason="RLIMIT_FSIZE is POSIX")
def test_plan_on_a_full_disk_writes_nothing(tmp_path: Path) -> None:
    # the tour JSON (~0.6 kB) fits under 4 kB; the picture (~10 kB) does not: neither appears
    code = FSIZE.format(imports="from planners.cli import main", limit=4096)
    code += "\n    sys.exit(main(sys.argv[1:]))\n"
    argv = ["plan", "--field", "3x3", "--planner", "greedy", "--no-reference"]
    argv += ["--out", str(tmp_path / "t.json"), "--png", str(tmp_path / "t.png")]
    done = _child(code, *argv)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "File too large" in done.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.fixture
def tiny_disk(tmp_path: Path) -> Any:
    """A 64 kB tmpfs at ``tmp_path / "disk"`` (root with mount rights only; else skipped)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", str(disk)], check=True)


def test_a_full_tmpfs_leaves_the_old_file(tiny_disk: Path, capsys: Any) -> None:
    target = tiny_disk / "summary.json"
    target.write_bytes(OLD)
    with pytest.raises(OSError) as caught:
        atomic_write_bytes(target, b"z" * 200_000)
    assert caught.value.errno == errno.ENOSPC
    assert target.read_bytes() == OLD and leftovers(tiny_disk) == []
    # the CLI on the full disk: one line, no file, no temporary file
    filler = tiny_disk / "filler"
    with pytest.raises(OSError):
        atomic_write_bytes(filler, b"f" * 64 * 1024)
    filler.write_bytes(b"f" * (56 * 1024))  # the disk nearly full: ~8 kB left
    out = tiny_disk / "t.json"
    rc = main(["plan", "--field", "20x20", "--planner", "serpentine", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "No space left on device" in err
    assert not out.exists() and leftovers(tiny_disk) == [] and target.read_bytes() == OLD


# ---------------------------------------------------------------------------- SIGKILL
def test_sigkill_mid_write_never_leaves_a_partial_file(tmp_path: Path) -> None:
    target = tmp_path / "weights.zip"
    target.write_bytes(OLD)
    code = """
    import sys, time
    from agri_gym.files import atomic_output
    with atomic_output(sys.argv[1]) as tmp, open(tmp, "wb") as fh:
        for k in range(400):
            fh.write(b"w" * 100_000)
            fh.flush()
            if k == 3:
                print("writing", flush=True)
            time.sleep(0.01)
    """
    proc = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(code), str(target)],
        stdout=subprocess.PIPE,
        text=True,
        env=ENV,
    )
    assert proc.stdout is not None and proc.stdout.readline() == "writing\n"
    proc.kill()
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert target.read_bytes() == OLD  # the old file, whole
    stale = leftovers(tmp_path)  # a killed writer cannot clean up: one hidden temporary file
    assert len(stale) == 1 and stale[0].name.startswith(".weights.zip.")
    atomic_write_text(target, "new")
    assert target.read_text() == "new"


def _rows_when(path: Path, at_least: int, proc: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_bytes().count(b"\n") >= at_least:
            return
        time.sleep(0.05)
    raise AssertionError(f"{path} never got {at_least} rows")


def _long_bench(results: Path, executor: str) -> list[str]:
    """A bench of 41 GA runs of about half a second each: a signal lands mid-run."""
    return [*agri_spray(), "bench", "--planners", "ga", "--time-limit", "0.5", "--instances",
            "3x3", "--seeds", "0-40", "--results", str(results), "--executor", executor,
            "--no-progress"]  # fmt: skip


def _resume_finished(argv: list[str], rows_path: Path) -> None:
    """A rerun over the finished GA rows' seeds runs nothing: every one is resumed."""
    kept = [r for r in read_jsonl(rows_path)[0] if r["planner"].startswith("ga")]
    seeds = ",".join(str(r["seed"]) for r in kept)
    k = argv.index("--seeds")
    rerun = [*argv[: k + 1], seeds, *argv[k + 2 :]]
    again = subprocess.run(rerun, capture_output=True, text=True, timeout=120, env=ENV)
    assert again.returncode == 0, again.stderr
    assert f"0 new rows, {len(kept)} resumed" in again.stdout


def test_sigkill_mid_bench_keeps_whole_rows_and_resumes(tmp_path: Path) -> None:
    argv = _long_bench(tmp_path, "serial")
    rows_path = tmp_path / "paper" / "rows.jsonl"
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV)
    _rows_when(rows_path, 3, proc)
    proc.kill()
    proc.communicate(timeout=30)
    rows, good = read_jsonl(rows_path)
    assert len(rows) >= 3 and b"\n" not in rows_path.read_bytes()[good:]  # at most a torn tail
    assert not (tmp_path / "paper" / "rows.csv").exists()  # a run's tables come at its end
    _resume_finished(argv, rows_path)


# ----------------------------------------------------------------------------- Ctrl-C
@pytest.mark.parametrize("planner", ["ga", "qubo"])
def test_ctrl_c_during_plan_says_one_line_and_writes_nothing(tmp_path: Path, planner: str) -> None:
    argv = [*agri_spray(), "plan", "--field", "12x12", "--planner", planner, "--time-limit", "60"]
    argv += ["--no-reference", "--out", str(tmp_path / "t.json"), "--png", str(tmp_path / "t.png")]
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=ENV,
        preexec_fn=sigint_as_from_a_terminal,
        start_new_session=True,  # its own process group: Ctrl-C reaches all of it, as in a shell
    )
    assert proc.stdout is not None and proc.stdout.readline().startswith("field: 12x12")
    time.sleep(0.5)  # planning now (60 s of budget)
    os.killpg(proc.pid, signal.SIGINT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert err == "agri-spray plan: interrupted; nothing half-written is left\n"
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_during_bench_keeps_rows_and_the_last_tables(tmp_path: Path) -> None:
    first = [*agri_spray(), *BENCH, "--seeds", "0", "--results", str(tmp_path)]
    assert subprocess.run(first, capture_output=True, timeout=120, env=ENV).returncode == 0
    run = tmp_path / "paper"
    tables = {n: (run / n).read_bytes() for n in ("rows.csv", "summary.json", "table.md")}
    argv = _long_bench(tmp_path, "process")  # the default executor: a worker process
    rows_path = run / "rows.jsonl"
    before = rows_path.read_bytes().count(b"\n")
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
        preexec_fn=sigint_as_from_a_terminal,
        start_new_session=True,
    )  # fmt: skip
    _rows_when(rows_path, before + 3, proc)
    os.killpg(proc.pid, signal.SIGINT)
    _out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("agri-spray bench: interrupted:") and last.endswith("to resume")
    assert "Traceback" not in err
    assert {n: (run / n).read_bytes() for n in tables} == tables  # the last run's, whole
    _rows, good = read_jsonl(rows_path)
    assert good == rows_path.stat().st_size and leftovers(tmp_path) == []
    _resume_finished(argv, rows_path)


# ------------------------------------------------------------------ one atomic writer
#: Writes outside agri_gym.files that are not outputs, each with its reason.
NOT_OUTPUTS = {
    ("agri_gym/files.py", "os.replace"): "the atomic writer itself",
    ("agri_gym/files.py", "os.open"): "the append-only log writer itself",
    ("planners/bench/io.py", "open r+b"): "drops a torn last line of the append-only log",
    ("planners/bench/executors.py", "open w"): "a kernel control file (/proc/self/clear_refs)",
    ("planners/cli/__init__.py", "os.open"): "os.devnull, for a closed pipe",
    ("scripts/f2c_export.py", "os.replace"): "runs without the project (its own atomic write)",
    ("scripts/f2c_export.py", "open w"): "runs without the project (its own atomic write)",
}
WRITE_CALLS = {"write_text", "write_bytes", "savefig", "save", "savez", "savez_compressed",
               "to_csv", "to_file"}  # fmt: skip


def _write_kind(call: ast.Call) -> str | None:
    """What kind of file write ``call`` is, if it is one."""
    func = call.func
    name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
    value = func.value if isinstance(func, ast.Attribute) else None
    owner = value.id if isinstance(value, ast.Name) else None
    if name in WRITE_CALLS:
        return name
    if owner == "shutil" and name in ("copy", "copy2", "copyfile", "copytree", "move"):
        return f"shutil.{name}"
    if owner == "os" and name in ("replace", "rename"):
        return f"os.{name}"
    if name in ("replace", "rename") and len(call.args) == 1 and not call.keywords:
        return None if owner in ("dataclasses", "re") else f"Path.{name}"
    if owner in ("json", "pickle") and name == "dump":
        return f"{owner}.dump"
    if owner == "os" and name == "open":
        flags = ast.unparse(call.args[1]) if len(call.args) > 1 else ""
        return "os.open" if any(f in flags for f in ("O_WRONLY", "O_RDWR", "O_CREAT")) else None
    if name in ("open", "fdopen"):
        at = 0 if isinstance(func, ast.Attribute) and owner not in ("os", "io") else 1
        mode = call.args[at] if len(call.args) > at else None
        mode = mode or next((k.value for k in call.keywords if k.arg == "mode"), None)
        text = mode.value if isinstance(mode, ast.Constant) else ""
        return f"open {text}" if isinstance(text, str) and set(text) & set("wax+") else None
    return None


def _inside_atomic(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    """Whether ``node`` sits in a ``with atomic_output(...)`` / ``atomic_outputs`` block."""
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.With):
            for item in node.items:
                call = item.context_expr
                if isinstance(call, ast.Call):
                    f = call.func
                    name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
                    if name in ("atomic_output", "atomic_outputs"):
                        return True
    return False


def test_every_file_is_written_through_agri_gym_files() -> None:
    found = []
    for room in ("agri_gym", "planners", "scripts"):
        for path in sorted((REPO / room).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            parents = {c: n for n in ast.walk(tree) for c in ast.iter_child_nodes(n)}
            rel = path.relative_to(REPO).as_posix()
            for node in ast.walk(tree):
                kind = _write_kind(node) if isinstance(node, ast.Call) else None
                if kind and (rel, kind) not in NOT_OUTPUTS and not _inside_atomic(node, parents):
                    found.append(f"{rel}:{node.lineno}: {kind}: {ast.unparse(node)[:70]}")
    assert not found, "write these through agri_gym.files:\n" + "\n".join(found)
