"""What planners read about energy: per-metre rates, leg energies and every sortie's energy.

The energy twin of :mod:`agri_gym.costs`: planners optimise the energy of a mission from here and
never from :mod:`agri_gym.energy` or :mod:`agri_gym.rotor` directly; the scorer
(:func:`agri_gym.score_tour`) reports it. The mass on a leg is the empty mass plus the liquid
still on board (it drops by each cell's dose as it is sprayed), so a leg's energy depends on
where in its sortie it is flown:

* :func:`cruise_energy_j_per_m` (``P(V, m) / V``), :func:`leg_energies_j` and
  :func:`travel_energy_matrix`: a leg flown at cruise speed at a given mass (exact under
  ``"paper"``, a proxy under ``"stop-and-turn"``, as :func:`agri_gym.costs.travel_time_matrix`);
* :class:`SortieEnergies`: the energy of every sortie ``station, o_i .. o_j, station`` of one
  visiting order, the split's table (:func:`planners.split` with ``objective="energy"``).

:class:`SortieEnergies` is exact under ``"paper"`` (closed form). Under ``"stop-and-turn"`` it
prices the scorer's own quadrature points (:func:`agri_gym.energy.path_power_points`): each leg's
energy in the order's runs is a smooth function of its mass, kept as a Chebyshev interpolant of
degree :data:`MASS_DEGREE` on mass intervals at most the empty mass wide, and the runs a sortie
cuts (its first and last run, the out-leg and the leg home, merged where the headings agree as
the scorer merges them) are priced exactly or as interpolants of the mass they carry. Measured
against :func:`agri_gym.score_tour` on T40 fields (``tests/test_energy_planning.py``): within
1e-11 relative; :data:`ENERGY_RTOL` is the margin the split keeps below ``battery_wh``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from agri_gym.drone import DroneSpec
from agri_gym.energy import PowerPoints, path_power_points, paths_power_points, tour_energy_j
from agri_gym.field import Field, check_field
from agri_gym.motion import split_runs, tour_polyline
from agri_gym.sorties import LIMIT_RTOL

__all__ = [
    "ENERGY_RTOL",
    "MASS_DEGREE",
    "MassGrid",
    "SortieEnergies",
    "battery_j",
    "build_units",
    "cruise_energy_j_per_m",
    "estimated_build_s",
    "least_power_w",
    "leg_energies_j",
    "most_power_w",
    "sorties_energy_j",
    "travel_energy_matrix",
]

#: Degree of the Chebyshev interpolants in mass (error ~1e-13 relative on the T40's 50-90 kg).
MASS_DEGREE = 12
#: Seconds per work unit (:func:`build_units`: a target, plus its straight runs) a stop-and-turn
#: :class:`SortieEnergies` takes to build before one is measured: 0.5-0.9 ms measured on a
#: shared core (1,280 targets: a greedy order, 1,550 units, 0.84 s; a swath tour, 4,080 units,
#: 3.7 s). A rate per target could not see the order: the swath tour took 2.9 ms a target.
BUILD_S_PER_TARGET = 1e-3
#: A straight run of ``L`` targets costs ``L^3 / RUN_UNITS_DIVISOR`` units (:func:`build_units`).
RUN_UNITS_DIVISOR = 500.0
#: Targets below which a build is too short to measure the rate from.
_MEASURE_FROM = 200
#: The last measured rate (seconds per target), updated by every large stop-and-turn build (the
#: largest of the last three skipped too many re-splits: the load comes and goes).
_measured_rate = [BUILD_S_PER_TARGET]
#: Points x nodes priced in one block by the vectorised passes (bounds their memory).
_POINTS_PER_BLOCK = 2_000_000
#: The relative margin :class:`SortieEnergies` is trusted to (its measured error is ~1e-12).
ENERGY_RTOL = 1e-9


def _energy_drone(field: Field) -> DroneSpec:
    field = check_field(field)
    drone = field.drone
    if not drone.has_energy_model:
        raise ValueError(
            "the drone has no energy model: set DroneSpec.rotor and empty_mass_kg "
            "(DroneSpec.preset('t40') has both)"
        )
    return drone


def cruise_energy_j_per_m(field: Field, mass_kg: float | np.ndarray) -> np.ndarray:
    """Joules per metre at the cruise speed at ``mass_kg``: ``P(V, m) / V`` (vectorised).

    Raises:
        ValueError: the drone has no energy model, or a mass is not finite and positive.
    """
    drone = _energy_drone(field)
    return np.asarray(drone.power_w(drone.speed_mps, mass_kg) / drone.speed_mps)


def leg_energies_j(
    field: Field, a_cells: np.ndarray, b_cells: np.ndarray, mass_kg: float | np.ndarray
) -> np.ndarray:
    """Energy of legs ``a -> b`` flown at cruise speed at ``mass_kg`` (distance x rate).

    Exact under ``"paper"``; under ``"stop-and-turn"`` a proxy that leaves out the runs'
    starts and stops, as :func:`agri_gym.costs.travel_time_matrix` does for time.
    """
    dist = field.leg_distances_m(np.asarray(a_cells), np.asarray(b_cells))
    return np.asarray(dist * cruise_energy_j_per_m(field, mass_kg))


def travel_energy_matrix(field: Field, mass_kg: float) -> np.ndarray:
    """Energy in joules between target cells at ``mass_kg`` (indexed like ``field.targets``).

    The distance matrix times :func:`cruise_energy_j_per_m`: exact under ``"paper"``, the same
    kind of proxy as :func:`agri_gym.costs.travel_time_matrix` under ``"stop-and-turn"``.
    """
    return np.asarray(field.distance_matrix_m * cruise_energy_j_per_m(field, mass_kg))


def least_power_w(field: Field) -> float:
    """A lower bound on the power the drone ever draws (empty, at its best speed up to V).

    Every flight of ``T`` seconds then costs at least ``least_power_w * T`` joules and every
    flight of ``d`` metres at least ``least_power_w * d / V`` (no speed is above ``V``).
    """
    drone = _energy_drone(field)
    speeds = np.linspace(0.0, drone.speed_mps, 4001)
    power = drone.power_w(speeds, float(drone.empty_mass_kg))  # type: ignore[arg-type]
    # the grid's minimum is above the true one by less than a step's curvature: keep 1 %
    return float(power.min()) * 0.99


def most_power_w(field: Field, mass_kg: float | None = None) -> float:
    """An upper bound on the power the drone ever draws (its heaviest load, any speed up to V).

    Every sortie of ``T`` seconds (under the motion model) then costs at most
    ``most_power_w * T`` joules: a split for time can tell where the battery cannot bind.

    Args:
        field: the field (its drone's power model, its tank or total dose).
        mass_kg: the bound at this mass instead (power grows with mass, so it bounds every
            stretch flown at this mass or lighter); None: the full tank's.
    """
    drone = _energy_drone(field)
    if mass_kg is None:
        cap = float(field.target_dose_l.sum()) if drone.tank_l is None else drone.tank_l
        mass_kg = float(drone.empty_mass_kg) + drone.liquid_density_kg_l * cap  # type: ignore[arg-type]
    speeds = np.linspace(0.0, drone.speed_mps, 4001)
    # the grid's maximum is below the true one by less than a step's curvature: add 1 %
    return float(drone.power_w(speeds, mass_kg).max()) * 1.01


@dataclass(frozen=True)
class MassGrid:
    """Chebyshev interpolation in mass on ``chunks`` intervals of ``width_kg`` from ``lo_kg``.

    Attributes:
        lo_kg: the lowest mass.
        width_kg: each interval's width (at most the empty mass: the error then stays
            ~1e-10 relative or better at degree 12, as the power's singularity at ``m = 0``
            lies at least 3 half-widths away).
        chunks: the number of intervals.
        degree: the interpolants' degree.
    """

    lo_kg: float
    width_kg: float
    chunks: int
    degree: int = MASS_DEGREE

    @classmethod
    def for_field(cls, field: Field) -> MassGrid:
        """The masses a sortie of ``field`` can fly at: empty to a full tank (or all the dose)."""
        drone = _energy_drone(field)
        empty = float(drone.empty_mass_kg)  # type: ignore[arg-type]
        cap = float(field.target_dose_l.sum()) if drone.tank_l is None else drone.tank_l
        span = max(drone.liquid_density_kg_l * cap * (1 + 1e-6), 1e-3 * empty)
        chunks = max(1, math.ceil(span / empty))
        return cls(empty, span / chunks, chunks)

    @property
    def nodes_kg(self) -> np.ndarray:
        """``(chunks, degree + 1)``: the masses the interpolants are fitted at."""
        n = self.degree + 1
        x = np.cos(np.pi * (np.arange(n) + 0.5) / n)
        left = self.lo_kg + self.width_kg * np.arange(self.chunks)
        return left[:, None] + 0.5 * self.width_kg * (x[None, :] + 1.0)

    def fit(self, values: np.ndarray) -> np.ndarray:
        """Chebyshev coefficients of values at :attr:`nodes_kg` (``(..., chunks, degree + 1)``)."""
        n = self.degree + 1
        k = np.arange(n) + 0.5
        basis = (2.0 / n) * np.cos(np.pi * np.outer(np.arange(n), k) / n)
        basis[0] *= 0.5
        return np.asarray(values @ basis.T)

    def evaluate(self, coef: np.ndarray, which: np.ndarray, mass_kg: np.ndarray) -> np.ndarray:
        """``coef[which]`` (``(K, chunks, degree + 1)`` coefficients) at ``mass_kg`` (Clenshaw)."""
        m = np.asarray(mass_kg, dtype=float)
        which = np.broadcast_to(np.asarray(which, dtype=np.int64), m.shape)
        chunk = np.clip(((m - self.lo_kg) // self.width_kg).astype(np.int64), 0, self.chunks - 1)
        z = 2.0 * (m - self.lo_kg - chunk * self.width_kg) / self.width_kg - 1.0
        b1 = np.zeros(m.shape)
        b2 = np.zeros(m.shape)
        for p in range(self.degree, 0, -1):
            b1, b2 = coef[which, chunk, p] + 2.0 * z * b1 - b2, b1
        return np.asarray(coef[which, chunk, 0] + z * b1 - b2)


# ------------------------------------------------------------------------ every sortie's energy
def _piece(parts: list[np.ndarray]) -> np.ndarray:
    """One polyline from pieces that share their end points (each piece's first is dropped)."""
    return np.concatenate([parts[0], *(p[1:] for p in parts[1:])])


class SortieEnergies:
    """The energy (J) of every sortie ``station, o_i .. o_j, station`` of one visiting order.

    ``order`` is the start first, then every other target once; positions ``i <= j`` count
    from 1 (``o_1`` is the first target after the start), as in :class:`agri_gym.costs.
    SortieCosts`. A sortie takes off with the litres of ``o_i .. o_j`` on board (the start's own
    dose is sprayed at take-off), the leg ``o_k -> o_{k+1}`` flies at ``E + rho (D[j] - D[k])``
    (``D`` the prefix sums of the order's doses) and the leg home empty, as the scorer has it.

    :meth:`table` gives every sortie of at most ``window`` targets at once (the split's table);
    :meth:`energies_j` any pairs. See the module docstring for what is exact.
    """

    def __init__(self, field: Field, order: np.ndarray) -> None:
        drone = _energy_drone(field)
        self.field = field
        self.drone = drone
        self.paper = drone.motion == "paper"
        arr = np.asarray(order, dtype=np.int64)
        body = arr[1:]
        self.m = m = body.size
        self.empty = float(drone.empty_mass_kg)  # type: ignore[arg-type]
        self.rho = drone.liquid_density_kg_l
        dose = field.target_dose_l[field.target_position[body]]
        self.D = np.concatenate([[0.0], np.cumsum(dose)])  # D[k]: litres of o_1 .. o_k
        station = np.full(m, field.start, dtype=np.int64)
        self.d_out = np.concatenate([[0.0], field.leg_distances_m(station, body)])
        self.d_home = np.concatenate([[0.0], field.leg_distances_m(body, station)])
        legs = field.leg_distances_m(body[:-1], body[1:]) if m > 1 else np.zeros(0)
        self.leg_m = np.concatenate([[0.0], legs, [0.0]])  # leg k: o_k -> o_{k+1}
        self.prefix = np.concatenate([[0.0, 0.0], np.cumsum(legs)])
        self.grid = MassGrid.for_field(field)
        if not self.paper and m > 0:
            t0 = time.perf_counter()
            self._stop_and_turn(field, body)
            if m >= _MEASURE_FROM:
                _measured_rate[0] = (time.perf_counter() - t0) / build_units(field, arr)

    # ---------------------------------------------------------------- masses and the band
    def _w(self, mass: float | np.ndarray) -> np.ndarray:
        return np.asarray(self.drone.power_w(self.drone.speed_mps, mass) / self.drone.speed_mps)

    def _power(self, at: PowerPoints, mass: np.ndarray) -> np.ndarray:
        """``seconds * P(speed, mass)`` of each point (``mass`` broadcast against the points)."""
        speed = at.speed_mps.reshape(at.speed_mps.shape + (1,) * (mass.ndim - 1))
        secs = at.seconds.reshape(speed.shape)
        return np.asarray(self.drone.power_w(speed, mass) * secs)

    def distance_lower_bound_m(self, i: int, j: np.ndarray) -> np.ndarray:
        """Sortie length: non-decreasing in ``j`` (for pruning by the battery)."""
        return np.asarray(self.d_out[i] + self.prefix[j] - self.prefix[i] + self.d_home[j])

    def _leg_band(self, window: int) -> np.ndarray:
        """``band[j, d]``: the legs ``o_{j-d} .. o_j`` in the order's runs at sortie ``j``'s masses.

        ``d`` legs (0 for ``d = 0``), ``(m + 1, window)``.
        """
        m = self.m
        j = np.arange(m + 1)[:, None]
        d = np.arange(1, window)[None, :]
        leg = j - d
        ok = leg >= 1
        legc = np.where(ok, leg, 1)
        mass = self.empty + self.rho * (self.D[j] - self.D[legc])
        if self.paper:
            e = self.leg_m[legc] * self._w(mass)
        else:
            e = self.grid.evaluate(self.leg_coef, legc, mass)
        e = np.where(ok, e, 0.0)
        return np.concatenate([np.zeros((m + 1, 1)), np.cumsum(e, axis=1)], axis=1)

    def table(self, window: int) -> np.ndarray:
        """``E[i, d]``: the energy of sortie ``o_i .. o_{i+d}`` for ``d < window`` (inf beyond)."""
        m = self.m
        window = max(1, min(int(window), m))
        i = np.arange(m + 1)[:, None]
        d = np.arange(window)[None, :]
        j = i + d
        ok = (i >= 1) & (j <= m)
        ii = np.broadcast_to(np.where(ok, i, 1), j.shape)
        jj = np.where(ok, j, 1)
        band = self._leg_band(window)
        out = self._energies(ii.ravel(), jj.ravel(), band).reshape(j.shape)
        return np.where(ok, out, np.inf)

    def energies_j(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """The energy of the sorties ``o_i .. o_j`` (``1 <= i <= j <= m``, broadcast)."""
        i, j = np.broadcast_arrays(np.asarray(i, np.int64), np.asarray(j, np.int64))
        if ((i < 1) | (j < i) | (j > self.m)).any():
            raise ValueError(f"sorties need 1 <= i <= j <= {self.m}")
        window = int((j - i).max(initial=0)) + 1
        return self._energies(i.ravel(), j.ravel(), self._leg_band(window)).reshape(i.shape)

    def _energies(self, i: np.ndarray, j: np.ndarray, band: np.ndarray) -> np.ndarray:
        take_off = self.empty + self.rho * (self.D[j] - self.D[i - 1])
        legs = band[j, j - i]
        if self.paper:
            return np.asarray(
                self.d_out[i] * self._w(take_off) + legs + self.d_home[j] * self._w(self.empty)
            )
        out = np.empty(i.size)
        alone = i == j
        out[alone] = self.alone[i[alone]]
        same = ~alone & (self.run_of_start[i] == self.run_of_end[j])
        key = self.same_offset[i[same]] + (j[same] - i[same] - 1)
        out[same] = self.same_run[key]
        cut = ~alone & ~same
        ic, jc = i[cut], j[cut]
        end_mass = self.empty + self.rho * (self.D[jc] - self.D[self.first_end_leg[ic]])
        first = self.grid.evaluate(self.first_coef, ic, end_mass)
        out[cut] = legs[cut] + first + self.last[jc]
        return out

    # ---------------------------------------------------------------- stop-and-turn tables
    def _stop_and_turn(self, field: Field, body: np.ndarray) -> None:
        m = self.m
        drone = self.drone
        points, leg_end = tour_polyline(field, body)
        self.points = points
        self.vtx = np.concatenate([[0, 0], leg_end]) if m > 1 else np.zeros(2, np.int64)
        n_seg = len(points) - 1
        seg_leg = np.zeros(max(n_seg, 0), dtype=np.int64)
        for k in range(1, m):
            seg_leg[self.vtx[k] : self.vtx[k + 1]] = k
        self.seg_leg = seg_leg
        seg_run, length, _ = split_runs(points)
        self.seg_run = seg_run
        self.cum = np.concatenate([[0.0], np.cumsum(length)])
        # the order's own points (runs as the order flies them), per leg as interpolants
        at = path_power_points(points, drone)
        self.order_at = PowerPoints(*(col[np.argsort(at.segment, kind="stable")] for col in at))
        nodes = self.grid.nodes_kg
        per_leg = np.zeros((m + 1, *nodes.shape))
        if n_seg:
            np.add.at(
                per_leg, seg_leg[self.order_at.segment], self._power(self.order_at, nodes[None])
            )
        self.leg_coef = self.grid.fit(per_leg)
        # every out-leg and leg home from one polyline: start, o_1, start, o_2, start, ...
        there_and_back = np.full(2 * m + 1, field.start, dtype=np.int64)
        there_and_back[1::2] = body
        legs_pts, legs_end = tour_polyline(field, there_and_back)
        ends = np.concatenate([[0], legs_end])
        self.out_legs = [legs_pts[ends[2 * k] : ends[2 * k + 1] + 1] for k in range(m)]
        self.home_legs = [legs_pts[ends[2 * k + 1] : ends[2 * k + 2] + 1] for k in range(m)]
        first_seg = np.flatnonzero(np.diff(np.concatenate([[-1], seg_run])) > 0)
        self.run_first_vertex = first_seg
        self.run_last_vertex = np.concatenate([first_seg[1:], [n_seg]])
        # the run the sortie's first leg flies in, and the run its last leg ends in
        self.run_of_start = np.full(m + 2, -1, dtype=np.int64)
        self.run_of_end = np.full(m + 2, -2, dtype=np.int64)
        if n_seg:
            self.run_of_start[1:m] = seg_run[self.vtx[1:m]]
            self.run_of_end[2 : m + 1] = seg_run[self.vtx[2 : m + 1] - 1]
        self._alone_table()
        self._first_table()
        self._last_table()
        self._same_run_table()

    def _order_energy(self, lo: int, hi: int, seg_mass: np.ndarray) -> np.ndarray:
        """The order's own energy of segments ``lo .. hi - 1`` (``seg_mass[s - lo]``)."""
        at = self.order_at
        a, b = np.searchsorted(at.segment, [lo, hi], side="left")
        sub = PowerPoints(*(col[a:b] for col in at))
        return self._power(sub, seg_mass[sub.segment - lo]).sum(axis=0)

    def _order_energies(self, lo: np.ndarray, hi: np.ndarray, k_end: np.ndarray) -> np.ndarray:
        """The order's own energy of segments ``lo[r] .. hi[r] - 1`` for each row, at the nodes.

        The mass on each segment is the node's mass on leg ``k_end[r]`` plus the litres sprayed
        from the segment's leg to that leg (``(rows, chunks, degree + 1)``, one vectorised pass
        in blocks of points).
        """
        at = self.order_at
        nodes = self.grid.nodes_kg
        a = np.searchsorted(at.segment, lo, side="left")
        b = np.searchsorted(at.segment, hi, side="left")
        out = np.zeros((lo.size, *nodes.shape))
        block = max(1, _POINTS_PER_BLOCK // max(1, nodes.size))
        row = 0
        while row < lo.size:
            # rows row .. stop - 1, about ``block`` points in all
            counts = b[row:] - a[row:]
            stop = row + max(1, int(np.searchsorted(np.cumsum(counts), block, side="right")))
            count = counts[: stop - row]
            owner = np.repeat(np.arange(row, stop), count)
            first = np.repeat(a[row:stop] - np.concatenate([[0], np.cumsum(count)[:-1]]), count)
            idx = first + np.arange(owner.size)
            seg = at.segment[idx]
            offset = self.rho * (self.D[k_end[owner]] - self.D[self.seg_leg[seg]])
            mass = nodes[None] + offset[:, None, None]
            speed = at.speed_mps[idx][:, None, None]
            energy = np.asarray(self.drone.power_w(speed, mass)) * at.seconds[idx][:, None, None]
            has = count > 0  # the rows' points are contiguous: sum each row's block
            starts = np.concatenate([[0], np.cumsum(count)[:-1]])[has]
            if starts.size:
                out[row:stop][has] = np.add.reduceat(energy, starts, axis=0)
            row = stop
        return out

    def _pieces_energy(
        self, pieces: list[list[np.ndarray]], masses: list[list[np.ndarray]]
    ) -> np.ndarray:
        """Energy of many stretches, each flown rest to rest, in one vectorised pass.

        ``pieces[k]``: the polylines of stretch ``k`` (joined end to start); ``masses[k]``: the
        mass of each of their segments (each ``(segments, ...)``, the same trailing shape for
        every stretch). Returns ``(len(pieces), ...)``.
        """
        polys = [_piece(parts) for parts in pieces]
        at, path = paths_power_points(polys, self.drone)
        n_seg = np.array([len(p) - 1 for p in polys], dtype=np.int64)
        offset = np.concatenate([[0], np.cumsum(n_seg)[:-1]])
        mass = np.concatenate([np.concatenate(ms, axis=0) for ms in masses], axis=0)
        energy = self._power(at, mass[offset[path] + at.segment])
        out = np.zeros((len(polys), *mass.shape[1:]))
        np.add.at(out, path, energy)
        return out

    def _alone_table(self) -> None:
        m = self.m
        self.alone = np.zeros(m + 1)
        pieces, masses = [], []
        for k in range(1, m + 1):
            out, home = self.out_legs[k - 1], self.home_legs[k - 1]
            full = self.empty + self.rho * (self.D[k] - self.D[k - 1])
            pieces.append([out, home])
            masses.append([np.full(len(out) - 1, full), np.full(len(home) - 1, self.empty)])
        self.alone[1:] = self._pieces_energy(pieces, masses)

    def _first_table(self) -> None:
        """``first_coef[i]``: the sortie's first run and out-leg, less the order's price.

        The order's price of the same segments is taken off; a function of the mass on the last
        leg of that run.
        """
        m = self.m
        nodes = self.grid.nodes_kg
        self.first_coef = np.zeros((m + 1, *nodes.shape))
        self.first_end_leg = np.ones(m + 1, dtype=np.int64)
        if m < 2:
            return
        v = self.vtx[1:m].astype(np.int64)
        end = self.run_last_vertex[self.seg_run[v]]
        k_end = self.seg_leg[end - 1]
        self.first_end_leg[1:m] = k_end
        pieces, masses = [], []
        for row in range(m - 1):
            vi, ei = int(v[row]), int(end[row])
            # mass of each order segment and of the out-leg, with the mass on leg k_end a node
            offset = self.rho * (self.D[k_end[row]] - self.D[self.seg_leg[vi:ei]])
            seg_mass = nodes[None] + offset[:, None, None]
            out = self.out_legs[row]
            out_mass = nodes + self.rho * (self.D[k_end[row]] - self.D[row])
            pieces.append([out, self.points[vi : ei + 1]])
            masses.append([np.broadcast_to(out_mass, (len(out) - 1, *nodes.shape)), seg_mass])
        values = self._pieces_energy(pieces, masses) - self._order_energies(v, end, k_end)
        self.first_coef[1:m] = self.grid.fit(values)

    def _last_table(self) -> None:
        """``last[j]``: the sortie's last run and the leg home, less the order's price."""
        m = self.m
        self.last = np.zeros(m + 1)
        if m < 2:
            return
        pieces, masses, order_e = [], [], []
        for j in range(2, m + 1):
            v = int(self.vtx[j])
            r = int(self.seg_run[v - 1])
            begin = int(self.run_first_vertex[r])
            seg_mass = self.empty + self.rho * (self.D[j] - self.D[self.seg_leg[begin:v]])
            home = self.home_legs[j - 1]
            pieces.append([self.points[begin : v + 1], home])
            masses.append([seg_mass, np.full(len(home) - 1, self.empty)])
            order_e.append(float(self._order_energy(begin, v, seg_mass)))
        self.last[2:] = self._pieces_energy(pieces, masses) - np.asarray(order_e)

    def _same_run_table(self) -> None:
        """``same_run``: sorties ``o_i .. o_j`` (``i < j``) inside one run of the order.

        Priced exactly from their own polylines (out-leg, the one straight run through them,
        the leg home), all in one vectorised pass.
        """
        m = self.m
        offsets = np.zeros(m + 2, dtype=np.int64)
        pieces: list[list[np.ndarray]] = []
        masses: list[list[np.ndarray]] = []
        for i in range(1, m):
            offsets[i] = len(pieces)
            r = self.run_of_start[i]
            j = i + 1
            while j <= m and self.run_of_end[j] == r:
                vi, vj = int(self.vtx[i]), int(self.vtx[j])
                out, home = self.out_legs[i - 1], self.home_legs[j - 1]
                take_off = self.empty + self.rho * (self.D[j] - self.D[i - 1])
                seg_mass = self.empty + self.rho * (self.D[j] - self.D[self.seg_leg[vi:vj]])
                pieces.append([out, self.points[vi : vj + 1], home])
                masses.append(
                    [np.full(len(out) - 1, take_off), seg_mass, np.full(len(home) - 1, self.empty)]
                )
                j += 1
        self.same_offset = offsets
        self.same_run = self._pieces_energy(pieces, masses) if pieces else np.zeros(0)


def build_units(field: Field, order: np.ndarray | Sequence[int]) -> float:
    """The work of building :class:`SortieEnergies` for ``order`` (the start first), in units.

    One per target (its out-leg, leg home and order leg), plus ``L^3 / 500`` for each straight
    run of ``L`` targets (the sorties inside a run are priced on their own polylines, ``~L^3 / 6``
    segments, but in one vectorised pass): fitted to builds of greedy, serpentine and swath
    orders of 664 and 1,280 targets on a shared core (a swath tour of 1,280 targets, runs of up to
    40, took 2-3.5x a greedy order's 0.84 s). Runs are found from the targets' grid steps (a
    leg's direction in cells), without the polyline: an estimate, exact where no leg detours.
    """
    arr = np.asarray(order, dtype=np.int64)
    n = float(max(arr.size - 1, 0))
    if arr.size < 3:
        return n
    r, c = np.divmod(arr[1:], field.cols)
    dr, dc = np.diff(r), np.diff(c)
    g = np.maximum(np.gcd(dr, dc), 1)
    step = (dr // g) * (2 * field.cols + 1) + dc // g
    new_run = np.concatenate([[True], step[1:] != step[:-1]])
    # targets per run: a run of k legs in one direction strings k + 1 targets
    legs = np.diff(np.concatenate([np.flatnonzero(new_run), [step.size]])).astype(float)
    length = legs + 1.0
    return n + float((length**3).sum()) / RUN_UNITS_DIVISOR


def estimated_build_s(
    field: Field, n_targets: int | None = None, order: np.ndarray | Sequence[int] | None = None
) -> float:
    """Seconds a :class:`SortieEnergies` of ``field`` is expected to take to build.

    Near zero under ``"paper"``; under ``"stop-and-turn"`` the work (:func:`build_units` of
    ``order``; without one, ``n_targets`` units and as many again for runs of a few targets)
    times the rate of the last large build in this process (:data:`BUILD_S_PER_TARGET` before
    one), x 1.25. Planners keep this much of their budget for it.

    Args:
        field: the field (its drone's motion model).
        n_targets: the targets of the order to price (its start included); ``None``: every
            target of ``field`` (an order of part of a mission is cheaper to build).
        order: the order to price (the start first), if known: its runs are counted.
    """
    n = field.n_targets if n_targets is None else int(n_targets)
    if not field.drone.has_energy_model or field.drone.motion == "paper":
        return 1e-6 * n
    units = build_units(field, order) if order is not None else 2.0 * n
    return 1.25 * _measured_rate[0] * units


def battery_j(drone: DroneSpec) -> float:
    """The battery in joules as the split may fill it (its tolerance, less :data:`ENERGY_RTOL`)."""
    if drone.battery_wh is None:
        return math.inf
    return drone.battery_wh * 3600.0 * (1 + LIMIT_RTOL) * (1 - ENERGY_RTOL)


def sorties_energy_j(field: Field, sorties: Sequence[Sequence[int]]) -> np.ndarray:
    """The exact energy (J) of each sortie ``station, c_1 .. c_k, station``, in one pass.

    Each sortie takes off with the litres of its cells and lands empty, priced as the scorer
    prices it (:func:`agri_gym.energy.tour_energy_j`); the sorties are independent, so a local
    search can price many candidate sorties at once. The start cell's own dose is sprayed at
    take-off and changes no leg's mass, so a sortie may or may not list it.

    Raises:
        ValueError: the drone has no energy model, a sortie is empty or holds a non-target.
    """
    drone = _energy_drone(field)
    del drone
    start = field.start
    cells: list[int] = [start]
    is_return: list[bool] = [False]
    doses: list[float] = []
    pos = field.target_position
    for sortie in sorties:
        body = [int(c) for c in sortie if int(c) != start]
        if not body:
            raise ValueError("sorties_energy_j: a sortie needs a target other than the start")
        arr = np.asarray(body, dtype=np.int64)
        if ((arr < 0) | (arr >= field.n_cells)).any() or (pos[arr] < 0).any():
            raise ValueError("sorties_energy_j: a sortie may hold target cells only")
        cells += [*body, start]
        is_return += [False] * len(body) + [True]
        doses.append(float(field.target_dose_l[pos[arr]].sum()))
    if not doses:
        return np.zeros(0)
    doses[0] += float(field.target_dose_l[pos[start]])
    tour = np.asarray(cells, dtype=np.int64)
    dist = field.leg_distances_m(tour[:-1], tour[1:])
    legs = tour_energy_j(field, tour, dist, np.asarray(is_return), tuple(doses))
    leg_sortie = np.cumsum(np.asarray(is_return[:-1], dtype=np.int64))
    return np.bincount(leg_sortie, weights=legs, minlength=len(doses))[: len(doses)]
