"""Shared fixtures: tiny hand-built fields with hand-computed flight times (jumanji style)."""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import json
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from agri_gym import DroneSpec, Field
from agri_gym.public_data import ENV_VAR, find_dataset, shared_root

# Keep hypothesis quick and reproducible in CI.
settings.register_profile("ci", max_examples=40, deadline=None, derandomize=True)
settings.register_profile("dev", max_examples=60, deadline=None)
# The fuzzing's deep run (tests/test_fuzz_core.py, -m slow): 10,000 examples an entry point.
settings.register_profile(
    "deep",
    max_examples=10_000,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the geometry's numba kernels once, before any test times a planner.

    On a fresh clone numba compiles them on first use (seconds, then cached on disk); a
    planner's time limit must not pay for that inside a timed test.
    """
    import numpy as np

    field = Field.from_ascii("S..\n.#.\n...")
    field.leg_distances_m(np.array([0, 1]), np.array([8, 7]))
    field.nearest_targets(2)
    field.distance_matrix_m  # noqa: B018
    # a fresh venv compiles OR-Tools' bytecode on its first import: not inside a timed plan()
    with contextlib.suppress(ImportError):
        from ortools.constraint_solver import pywrapcp  # noqa: F401


def shared_data(name: str) -> Path:
    """A public data set's folder (:mod:`agri_gym.public_data`), or skip the test saying why."""
    path = find_dataset(name)
    if path is None:
        pytest.skip(
            f"public data set {name!r} not found at {shared_root() / name} "
            f"(set {ENV_VAR} to the folder of data sets)"
        )
    return path


#: 3x3 with a no-fly centre. Targets 0,1,2,3,5,6,7,8 (8 of them), start 0.
RING_ART = """
S..
.#.
...
"""


@pytest.fixture
def ring_field() -> Field:
    return Field.from_ascii(RING_ART, name="ring-3x3")


@pytest.fixture
def field_6x6() -> Field:
    return Field.rectangle(6, 6)


def every_split(
    field: Field, order: list[int], head: list[int] | None = None
) -> Iterator[list[int]]:
    """Every tour that cuts ``order`` into sorties (a landing after any of its cells).

    ``head``: sorties flown before (from the start, back at the start) that every tour begins
    with; ``order``'s start is then not repeated.
    """
    body = order[1:]
    for mask in itertools.product([False, True], repeat=len(body) - 1):
        tour = list(head) if head else [order[0]]
        for k, cell in enumerate(body):
            tour.append(cell)
            if k < len(body) - 1 and mask[k]:
                tour.append(field.start)
        tour.append(field.start)
        yield tour


#: Small T40 fields' outlines (obstacles, a no-spray cell) shared by the energy tests.
T40_ARTS = ["S..\n.#.\n...", "..S.\n....\n-#..", "S..#\n.#..", "S....\n....."]


def t40_field(art: str, motion: str, rate: float, **drone: float | None) -> Field:
    """A T40-like drone on an ASCII field of 11 m cells at ``rate`` L/ha (drone fields set)."""
    base = Field.from_ascii(art, cell_width_m=11.0).with_dose(rate)
    return base.with_drone(dataclasses.replace(DroneSpec.preset("t40"), motion=motion, **drone))


@st.composite
def t40_orders(draw: st.DrawFn, battery_optional: bool = True) -> tuple[Field, list[int]]:
    """A small T40 field (motion, dose, tank, Wh battery, turnaround drawn) and a random order."""
    art = draw(st.sampled_from(T40_ARTS))
    motion = draw(st.sampled_from(["paper", "stop-and-turn"]))
    rate = draw(st.floats(200.0, 2500.0))
    tank = draw(st.one_of(st.none(), st.floats(3.0, 40.0)))
    wh = st.floats(8.0, 80.0)
    battery = draw(st.one_of(st.none(), wh) if battery_optional else wh)
    turnaround = draw(st.sampled_from([0.0, 60.0]))
    try:
        field = t40_field(
            art, motion, rate, tank_l=tank, battery_wh=battery, turnaround_s=turnaround
        )
    except ValueError:  # a tank the drone cannot lift: a field that can
        field = t40_field(art, motion, 200.0, tank_l=10.0, battery_wh=None)
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    others = [int(t) for t in field.targets if t != field.start]
    return field, [field.start, *(int(c) for c in rng.permutation(others))]


def sigint_as_from_a_terminal() -> None:
    """A child's ``preexec_fn``: SIGINT delivered as a terminal's Ctrl-C delivers it.

    A suite started in the background (``cmd &`` in a script, ``nohup``) hands its children
    SIGINT ignored (POSIX), and a Python started so installs no KeyboardInterrupt: the Ctrl-C
    tests would then see the run finish instead of stop.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def kernels_loaded_by(modules: tuple[str, ...], setup: str, run: str) -> list[str]:
    """The numba kernels of ``modules`` that ``run`` loads after ``setup``, in a fresh process.

    A fresh process, so that no earlier test's kernels hide a missing one: a kernel first met
    inside ``plan()`` loads there, or compiles there on a machine without numba's cache.

    Args:
        modules: the dotted names of the kernel modules to watch.
        setup: code that builds what ``run`` uses (kernels may load here).
        run: code whose kernel loads are reported.
    """
    code = "\n".join(
        [
            "import importlib, json",
            "from numba.core.dispatcher import Dispatcher",
            setup,
            f"mods = [importlib.import_module(m) for m in {list(modules)!r}]",
            "kernels = [getattr(m, n) for m in mods for n in dir(m)",
            "           if isinstance(getattr(m, n), Dispatcher)]",
            "before = [len(k.signatures) for k in kernels]",
            run,
            "print(json.dumps([k.__name__ for k, b in zip(kernels, before)",
            "                  if len(k.signatures) != b]))",
        ]
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=600
    )
    return list(json.loads(done.stdout.strip().splitlines()[-1]))
