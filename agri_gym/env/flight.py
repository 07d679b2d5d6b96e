"""The env's running flight: stop-and-turn time and the current sortie, one leg at a time.

:func:`agri_gym.score_tour` times a whole tour; the env needs the same number as the tour
grows, one leg per step, so that each step's reward is minus the *increase* of the scored time
of the tour so far (scored as if it ended there) and the episode's return is minus the
scorer's ``mission_time_s``. This keeps the state the scorer's rules need, and nothing else:

* stop-and-turn: the time of the closed runs, the length and heading of the open run (a new
  segment with the same heading extends it, :data:`agri_gym.motion.HEADING_TOL_RAD`; any other
  closes it; landing at the station closes it too). Run times come from
  :func:`agri_gym.motion.rest_to_rest_time_s`, the motion module's own formula;
* the paper model: distance / speed, the scorer's legs;
* tank and battery: the dose and flight time of the current sortie, and which targets still
  fit (:meth:`FlightState.fits`): the tank, ``battery_s`` and, with ``battery_wh``, the energy
  of the open sortie flown on to the target and home, priced by the scorer's own formula;
* energy (``track_energy``, a drone with a power model): the energy of the closed sorties and
  of the open one as if it landed now (:func:`agri_gym.energy.tour_energy_j`, the scorer's own
  function, on the open sortie's cells: its mass depends on every dose it sprays, so the open
  sortie is re-timed each step, O(its legs)). The increments add up to ``score_tour``'s
  ``energy_wh``.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from agri_gym import energy, motion
from agri_gym.costs import out_and_back_times_s
from agri_gym.energy_costs import battery_j, least_power_w, most_power_w, sorties_energy_j
from agri_gym.field import Field
from agri_gym.sorties import LIMIT_RTOL

__all__ = ["FlightState"]


class FlightState:
    """The running flight of one episode on ``field``."""

    def __init__(self, field: Field, *, track_energy: bool = False) -> None:
        self.field = field
        drone = field.drone
        # a battery in Wh needs the open sortie's cells for the mask (a battery_wh implies a
        # power model: DroneSpec refuses one without)
        self.track_energy = (track_energy or drone.battery_wh is not None) and (
            drone.has_energy_model
        )
        self.paper = drone.motion == "paper"
        self.v = drone.speed_mps
        self.limited = drone.limited
        self.tank = math.inf if drone.tank_l is None else drone.tank_l * (1 + LIMIT_RTOL)
        self.battery = math.inf if drone.battery_s is None else drone.battery_s * (1 + LIMIT_RTOL)
        self.battery_j = battery_j(drone) if self.track_energy else math.inf
        self.least_w = least_power_w(field) if math.isfinite(self.battery_j) else 0.0
        self.empty_w = (
            most_power_w(field, float(drone.empty_mass_kg))  # type: ignore[arg-type]
            if math.isfinite(self.battery_j)
            else math.inf
        )
        self._home_m: np.ndarray | None = None
        self.dose = field.target_dose_l
        pos = field.target_position
        self.start_pos = int(pos[field.start])
        self._home_s: np.ndarray | None = None
        self.reset()

    def reset(self) -> None:
        """Back at the start of the episode: at rest on the station, the first sortie open."""
        self.closed_s = 0.0  # closed runs (stop-and-turn) or all legs (paper)
        self.run_m = 0.0
        self.run_dir: tuple[float, float] | None = None
        self.sortie_dose = float(self.dose[self.start_pos])
        self.sortie_start_s = 0.0
        self.sortie_start_j = 0.0
        self.sortie_targets = 0
        self.closed_j = 0.0  # energy of the sorties flown home
        self.open_j = 0.0  # energy of the open sortie as if it landed where it is
        self.sortie_cells = [int(self.field.start)]

    # ---------------------------------------------------------------------------- timing
    def _rt(self, d: float) -> float:
        drone = self.field.drone
        return float(
            motion.rest_to_rest_time_s(d, drone.speed_mps, drone.accel_mps2, drone.jerk_mps3)
        )

    @property
    def time_s(self) -> float:
        """Scored flight time of the flight so far (as if it stopped now)."""
        if self.paper:
            return self.closed_s
        return self.closed_s + (self._rt(self.run_m) if self.run_m > 0 else 0.0)

    def fly(self, a: int, b: int, distance_m: float) -> float:
        """Fly the leg ``a -> b`` (target cells, ``distance_m`` its length); the time added."""
        before = self.time_s
        if self.paper:
            self.closed_s += distance_m / self.v
        else:
            for seg in self._segments(a, b, distance_m):
                self._extend(*seg)
        if self.track_energy:
            self.sortie_cells.append(int(b))
            landed = b == self.field.start
            joules = self._sortie_energy_j(landed)
            if landed:
                self.closed_j += joules
                self.open_j = 0.0
                self.sortie_cells = [int(self.field.start)]
            else:
                self.open_j = joules
        return self.time_s - before

    # ---------------------------------------------------------------------------- energy
    @property
    def energy_j(self) -> float:
        """Energy (J) of the flight so far, the open sortie as if it landed where it is."""
        return self.closed_j + self.open_j

    def _sortie_energy_j(self, landed: bool) -> float:
        """The scorer's energy of the open sortie (``sortie_cells``), flown home if ``landed``.

        Each sortie takes off at the station with the litres it sprays and its runs end there,
        so the tour's energy is the sum of its sorties'. A later sortie's first leg leaves the
        station with its whole dose; the first one's also sprayed the start, so the start's
        dose is added to the sortie's and sprayed on its first leg (the mass on that leg is
        the sortie's dose in both cases).
        """
        cells = np.asarray(self.sortie_cells, dtype=np.int64)
        if cells.size < 2:
            return 0.0
        pos = self.field.target_position
        sprayed = cells[1:-1] if landed else cells[1:]
        dose = float(self.dose[self.start_pos]) + float(self.dose[pos[sprayed]].sum())
        dist = self.field.leg_distances_m(cells[:-1], cells[1:])
        is_return = np.zeros(cells.size, dtype=bool)
        is_return[-1] = landed
        return float(energy.tour_energy_j(self.field, cells, dist, is_return, (dose,)).sum())

    def _segments(self, a: int, b: int, distance_m: float) -> list[tuple[float, float, float]]:
        ax, ay = self.field.centre_m(a)
        bx, by = self.field.centre_m(b)
        euclid = math.hypot(bx - ax, by - ay)
        if motion.is_detour(distance_m, euclid):
            pts = self.field.leg_waypoints_m(a, b)
        else:
            pts = [(ax, ay), (bx, by)]
        out = []
        for (px, py), (qx, qy) in itertools.pairwise(pts):
            length = math.hypot(qx - px, qy - py)
            if length > 0:
                out.append(((qx - px) / length, (qy - py) / length, length))
        return out

    def _extend(self, ux: float, uy: float, length: float) -> None:
        if self.run_dir is not None:
            wx, wy = self.run_dir
            angle = math.atan2(abs(ux * wy - uy * wx), ux * wx + uy * wy)
            if angle <= motion.HEADING_TOL_RAD:
                self.run_m += length
                return
            self.closed_s += self._rt(self.run_m)
        self.run_m = length
        self.run_dir = (ux, uy)

    def land(self) -> None:
        """A stop at the station: the open run ends there."""
        if not self.paper and self.run_m > 0:
            self.closed_s += self._rt(self.run_m)
        self.run_m = 0.0
        self.run_dir = None

    # --------------------------------------------------------------------------- sorties
    def visit(self, pos: int) -> None:
        """A target (position into ``field.targets``) joins the current sortie."""
        self.sortie_dose += float(self.dose[pos])
        self.sortie_targets += 1

    def new_sortie(self) -> None:
        """Refilled and swapped at the station: the next sortie starts empty."""
        self.sortie_dose = 0.0
        self.sortie_start_s = self.time_s
        self.sortie_start_j = self.energy_j
        self.sortie_targets = 0

    @property
    def liquid_left(self) -> float:
        """Share of the tank still free for this sortie's doses (1.0 without a tank)."""
        drone = self.field.drone
        if drone.tank_l is None:
            return 1.0
        return float(min(max(1.0 - self.sortie_dose / drone.tank_l, 0.0), 1.0))

    @property
    def battery_soc(self) -> float:
        """The battery's state of charge in this sortie, 1.0 full (1.0 without a battery).

        By energy when the drone has ``battery_wh`` (the open sortie's energy so far, as if
        it landed where it is: a sortie's mass depends on the doses still to come), else by
        flight time against ``battery_s``.
        """
        drone = self.field.drone
        if drone.battery_wh is not None and self.track_energy:
            used = (self.energy_j - self.sortie_start_j) / (3600.0 * drone.battery_wh)
        elif drone.battery_s is not None:
            used = (self.time_s - self.sortie_start_s) / drone.battery_s
        else:
            return 1.0
        return float(min(max(1.0 - used, 0.0), 1.0))

    @property
    def at_rest(self) -> bool:
        """Whether the UAV is at rest (on the station; under stop-and-turn no run is open)."""
        if self.paper:
            return self.sortie_targets == 0
        return self.run_dir is None

    def marginal_s(self, current: int, candidates: np.ndarray, legs_s: np.ndarray) -> np.ndarray:
        """What flying from target ``current`` to each candidate adds to :attr:`time_s`.

        ``legs_s`` is distance / speed to each candidate. Paper: the legs themselves. Stop-and-
        turn: exact for a straight leg (one that carries the open run on adds
        ``rt(run + d) - rt(run)``, any other ``rt(d)``); a leg that bends around an obstacle is
        timed rest to rest, ``rt(d)``.
        """
        if self.paper:
            return np.asarray(legs_s, dtype=float)
        drone = self.field.drone
        d = np.asarray(legs_s, dtype=float) * self.v
        out = motion.rest_to_rest_time_s(d, drone.speed_mps, drone.accel_mps2, drone.jerk_mps3)
        out = np.array(out, dtype=float, copy=True).reshape(d.shape)
        if self.run_dir is None or d.size == 0:
            return out
        targets = self.field.targets
        cols, w = self.field.cols, self.field.cell_width_m
        cur_r, cur_c = divmod(int(targets[current]), cols)
        dx = (targets[candidates] % cols - cur_c) * w
        dy = (targets[candidates] // cols - cur_r) * w
        euclid = np.hypot(dx, dy)
        wx, wy = self.run_dir
        straight = ~np.asarray(motion.is_detour(d, euclid)) & (euclid > 0)
        angle = np.arctan2(np.abs(dx * wy - dy * wx), dx * wx + dy * wy)
        on = np.flatnonzero(straight & (angle <= motion.HEADING_TOL_RAD))
        if on.size:
            rt = motion.rest_to_rest_time_s(
                self.run_m + d[on], drone.speed_mps, drone.accel_mps2, drone.jerk_mps3
            )
            out[on] = np.asarray(rt, dtype=float) - self._rt(self.run_m)
        return out

    @property
    def home_s(self) -> np.ndarray:
        """Rest-to-rest time of each target's leg home (by position), computed once."""
        if self._home_s is None:
            self._home_s = 0.5 * out_and_back_times_s(self.field, self.field.targets)
        return self._home_s

    def fits(self, current: int, candidates: np.ndarray, legs_s: np.ndarray) -> np.ndarray:
        """Which candidate targets (positions) fit the tank and leave battery to get home.

        ``legs_s`` is distance / speed from the current cell to each candidate. Under the
        paper model the time check is exact; under stop-and-turn it flies the leg there and the
        leg home each rest to rest (no merging with the open run), which never underestimates
        under the trapezoid profile (its run time is subadditive), so an offered target fits.

        With ``battery_wh`` a target fits only if the open sortie flown on to it and home is
        within the battery (:func:`agri_gym.energy_costs.battery_j`), its energy the scorer's
        own (:func:`agri_gym.energy_costs.sorties_energy_j`: the sortie takes off with the
        target's dose added). Only the targets two bounds cannot decide are priced so; with
        ``E(D)`` the energy of the sortie so far taking off with ``D`` litres and stopping where
        it is, ``r`` the open run's length (0 under the paper model), ``t`` the time bound
        above, ``P+`` the most power at the new take-off mass and ``P-`` the least power ever
        (:func:`agri_gym.energy_costs.most_power_w`, :func:`~agri_gym.energy_costs.least_power_w`,
        power grows with mass and every stretch flies at or below that mass):

        * fits: ``E(D + d_max) - P- rt(r) + P+ rt(r) + P+(d_max) out + P+(0) home <= battery``.
          Everything before the open run costs at most ``E(D + d_max)`` less the open run's
          share (at least ``P- rt(r)``); the open run, the leg there and the leg home fly at
          most ``rt(r)``, ``out`` and ``home`` seconds each (merged into one run, each part is
          flown no slower than rest to rest under the trapezoid profile), the open run at most
          at the new take-off mass, the leg there with the target's dose alone on board (the
          rest is sprayed: ``P+(d_max)``), the leg home empty (``P+(0)``);
        * over: ``E(D) - P+(D) rt(r) + P- (r + d_out + d_home) / V > battery``: the part before
          the open run costs at least that (the mass only grows with the dose) and the rest is
          at least that far at no more than ``V``.
        """
        ok = self.sortie_dose + self.dose[candidates] <= self.tank
        if math.isinf(self.battery) and math.isinf(self.battery_j):
            return np.asarray(ok)
        used = self.time_s - self.sortie_start_s
        if self.paper:
            out_s = np.asarray(legs_s, dtype=float)
        else:
            drone = self.field.drone
            # each leg flown rest to rest (straight legs here, detours looked up below)
            out_s = motion.rest_to_rest_time_s(
                legs_s * self.v, drone.speed_mps, drone.accel_mps2, drone.jerk_mps3
            )
            targets = self.field.targets
            cur_x, cur_y = self.field.centre_m(int(targets[current]))
            cx = (targets[candidates] % self.field.cols + 0.5) * self.field.cell_width_m
            cy = (targets[candidates] // self.field.cols + 0.5) * self.field.cell_width_m
            euclid = np.hypot(cx - cur_x, cy - cur_y)
            detour = np.flatnonzero(motion.is_detour(legs_s * self.v, euclid))
            for k in detour.tolist():
                out_s[k] = motion.tour_time_s(
                    self.field, [int(targets[current]), int(targets[candidates[k]])]
                )
        ok = np.asarray(ok & (used + out_s + self.home_s[candidates] <= self.battery))
        if math.isfinite(self.battery_j):
            ok = self._fits_energy(current, candidates, ok, np.asarray(out_s, dtype=float))
        return ok

    def _fits_energy(
        self, current: int, candidates: np.ndarray, ok: np.ndarray, out_s: np.ndarray
    ) -> np.ndarray:
        """``ok`` less the candidates whose sortie on to them and home is over ``battery_wh``."""
        if not ok.any():
            return ok
        drone = self.field.drone
        run_s = self._rt(self.run_m) if not self.paper and self.run_m > 0 else 0.0
        rho, empty = drone.liquid_density_kg_l, float(drone.empty_mass_kg)  # type: ignore[arg-type]
        dose = self.dose[candidates]
        d_max = float(dose[ok].max())
        # the open run flies at most the new take-off mass, the leg there only the target's
        # dose (all else is sprayed), the leg home empty
        run_w = most_power_w(self.field, empty + rho * (self.sortie_dose + d_max))
        out_w = most_power_w(self.field, empty + rho * d_max)
        tail = run_w * run_s + out_w * out_s + self.empty_w * self.home_s[candidates]
        # first without re-pricing the sortie so far: its T seconds cost E(D) >= P- T, and
        # heavier at most P+ T, so E(D + d_max) <= E(D) P+ / P-
        crude = self.open_j * run_w / self.least_w - self.least_w * run_s + tail
        if not (ok & (crude > self.battery_j)).any():
            return ok
        heavy = self._open_energy_j(d_max) if d_max > 0 else self.open_j
        upper = heavy - self.least_w * run_s + tail
        unsure = ok & (upper > self.battery_j)
        if not unsure.any():
            return ok
        now_w = most_power_w(self.field, empty + rho * self.sortie_dose)
        out_m = self.field.leg_distances_m(
            np.full(candidates.size, int(self.field.targets[current]), dtype=np.int64),
            self.field.targets[candidates],
        )
        far_m = self.run_m + out_m + self.home_m[candidates]
        lower = self.open_j - now_w * run_s + self.least_w * far_m / self.v
        ok = ok & ~(unsure & (lower > self.battery_j))
        priced = np.flatnonzero(unsure & ok)
        if priced.size:
            targets = self.field.targets
            body = self.sortie_cells[1:]
            sorties = [[*body, int(targets[candidates[k]])] for k in priced.tolist()]
            ok[priced[sorties_energy_j(self.field, sorties) > self.battery_j]] = False
        return ok

    def _open_energy_j(self, extra_l: float) -> float:
        """The open sortie's energy so far (stopping where it is) with ``extra_l`` more on board."""
        cells = np.asarray(self.sortie_cells, dtype=np.int64)
        if cells.size < 2:
            return 0.0
        pos = self.field.target_position
        dose = float(self.dose[self.start_pos]) + float(self.dose[pos[cells[1:]]].sum()) + extra_l
        dist = self.field.leg_distances_m(cells[:-1], cells[1:])
        is_return = np.zeros(cells.size, dtype=bool)
        return float(energy.tour_energy_j(self.field, cells, dist, is_return, (dose,)).sum())

    @property
    def home_m(self) -> np.ndarray:
        """Flight distance of each target's leg home (by position), computed once."""
        if self._home_m is None:
            targets = self.field.targets
            start = np.full(targets.size, self.field.start, dtype=np.int64)
            self._home_m = np.asarray(self.field.leg_distances_m(targets, start), dtype=float)
        return self._home_m
