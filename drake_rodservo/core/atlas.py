"""An atlas of the rod's shapes, explored from images: reachability and global guidance.

No pydrake and no model of the rod: an atlas is what a robot sees while it drives the grip
over its workspace (``rodservo explore``: along each ring about the clamp, from its middle
out, across and back, ``ring_sweeps``): at each stop the commanded pose r (x, y in metres,
yaw in radians) and the image features s. The rod's shape at a pose depends on the path
that led there (snap-through with hysteresis), so:

- a **jump** of the features between two consecutive stops of a segment, far larger than
  the atlas' own steps, is a fold crossed: the segment's entries after it are on another
  **branch**;
- two entries are **neighbours** when their poses are one lattice step apart and their
  shapes are close (no fold between them): moving between neighbours keeps the rod on its
  branch, so a path through neighbours is one the rod follows continuously; a jump the
  exploration made is kept as a one-way edge (the fold is crossed in the direction it was);
- the **verdict** on a target s* (``Atlas.verdict``): at the entries nearest it (pixel
  distance of the curves B s), the plane of shapes their neighbours span (a
  finite-difference Jacobian in the image); the target's distance from the nearest such
  plane against a threshold calibrated on the atlas itself (``threshold_px``): reachable,
  unreachable (a shape only a turned tool makes, for an x, y servo) or unknown;
- **guidance**: the shortest path through the graph from the entry the robot is at (its
  pose and first image) to the target's nearest entry, and the finite-difference
  Jacobian there (least squares over its neighbours, pixels per motion unit).
"""

from __future__ import annotations

import hashlib
import heapq
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

JUMP_FACTOR = 4.0  # a step of the features this many times the median step is a fold
JUMP_FLOOR_PX = 3.0  # ... and at least this large (px)
REACH_FACTOR = 2.0  # x the residual expected of a reachable target (see threshold_px)
THRESHOLD_FLOOR_PX = 1.0  # never below (the features' own noise is about 0.3 px)
NEIGHBOUR_STEPS = 1.5  # poses within this many lattice steps are neighbours
MIN_TURN_LAYERS = 1.0  # a turned tool's shape is told from an unexplored branch's only
# beyond one yaw layer (seed 0 of the benchmark: reachable targets on branches the
# exploration missed looked like turns of 9-14 degrees between the 0 and -15 layers)
OUT_OF_VIEW_STOPS = 3  # a sweep turns back after this many stops out of view (ViewCut)
FIT_STEPS = 2.5  # a local plane is fitted on the entries this near with no fold between
# (two rings: in a band of hysteresis the rings alternate branches)
FORMAT = "drake_rodservo atlas 1"
DEFAULT_YAWS_DEG = (-30.0, -15.0, 0.0, 15.0, 30.0)  # explore's default layers: the turns
# the benchmark's yaw class makes (5-30 deg), so a turned tool's shape is told apart
FINE_SPACING_M = 0.03  # explore's default lattice step; a coarser atlas says so


class AtlasError(ValueError):
    """An atlas file that cannot be used: foreign, truncated, or made for another scene."""


def sector_lattice(clamp, tangent: float, radii: tuple[float, float], half_angle: float,
                   spacing: float, yaws=(0.0,), back: bool = True) -> np.ndarray:  # fmt: skip
    """Poses (K, 3) on a serpentine path over an annulus sector about the clamp: rings of
    radius radii[0] .. radii[1] every `spacing`, each crossed along its arc (angles
    tangent +- half_angle, every `spacing` of arc), alternately one way and back, so that
    consecutive poses are at most about one spacing apart. One sweep per yaw in `yaws`
    (in that order), each from the same first pose; with `back`, each sweep returns along
    itself to that pose, so a fold crossed one way is crossed back (the other branch of a
    hysteresis is seen too)."""
    clamp = np.asarray(clamp, dtype=float)
    rings, base = np.arange(radii[0], radii[1] + 1e-9, spacing), []
    for i, r in enumerate(rings):
        count = max(int(np.ceil(2 * half_angle * r / spacing)), 1) + 1
        angles = np.linspace(tangent - half_angle, tangent + half_angle, count)
        angles = angles[::-1] if i % 2 else angles
        base.append(np.c_[clamp[0] + r * np.cos(angles), clamp[1] + r * np.sin(angles)])
    base = np.vstack(base)
    sweep = np.vstack([base, base[-2::-1]]) if back else base
    return np.vstack([np.c_[sweep, np.full(len(sweep), yaw)] for yaw in yaws])


def ring_sweeps(clamp, tangent: float, radii: tuple[float, float], half_angle: float,
                spacing: float, yaws=(0.0,)):  # fmt: skip
    """Stops (K, 3), their segments (K,) and offsets (K,): the rings of ``sector_lattice``,
    each its own segment per yaw (in that order), swept from the middle of its arc (the
    clamp's tangent, where a task starts) out to one end, across to the other and back to
    the middle; a stop's offset is its signed count of arc steps from the middle (where
    ``ViewCut`` turns a sweep back early). A segment begins from the rod at rest at its
    first stop (``run.atlas.explore_scenario`` places it), so a fold crossed on one ring,
    whose other family of shapes a continuous serpentine would carry over the rest of the
    sweep, ends with the ring; each stop but the ends is seen from both sides of a
    hysteresis. Started from the ring's end instead, the turned layers held a family of
    shapes 82-102 px from those the benchmark's turned tasks reach (their rod starts near
    the middle): on the 119 targets of seeds 0 and 1, 22 of 24 turned tools were refused
    against 24 of 24 from the middle, and 17 of 23 far targets judged reachable against 19."""
    clamp = np.asarray(clamp, dtype=float)
    stops, segments, offsets = [], [], []
    for yaw in yaws:
        for r in np.arange(radii[0], radii[1] + 1e-9, spacing):
            count = max(int(np.ceil(2 * half_angle * r / spacing)), 1) + 1
            angles = np.linspace(tangent - half_angle, tangent + half_angle, count)
            m = count // 2  # from the middle (the clamp's tangent) out, across, and back
            order = np.r_[np.arange(m, count), np.arange(count - 2, -1, -1), np.arange(1, m + 1)]
            angles = angles[order]
            stops.append(np.c_[clamp[0] + r * np.cos(angles), clamp[1] + r * np.sin(angles),
                               np.full(len(angles), yaw)])  # fmt: skip
            segments.append(np.full(len(angles), len(segments)))
            offsets.append(order - m)
    return np.vstack(stops), np.concatenate(segments), np.concatenate(offsets)


class ViewCut:
    """Where a sweep turns back: going out from a ring's middle on one side (offsets of
    ``ring_sweeps``), once the rod has been seen (on that side, or at the middle) and then
    OUT_OF_VIEW_STOPS stops in a row held no usable rod (out of the camera's view, or of
    the arm's reach), the stops farther out on that side are not visited; the sweep turns
    back from the last one. So the robot finds from its own images the sector it sees, and
    spends few stops beyond it: the lattice can be wide. A side where the rod was never
    seen is swept whole: with the tool turned by -30 degrees or more the arm hides the rod
    about the middle and it comes into view only past 30-40 degrees (cut there after 3
    stops, those layers held no usable rod at all)."""

    def __init__(self, segments, offsets):
        self.segments, self.offsets = np.asarray(segments), np.asarray(offsets)
        self._segment = None

    def visits(self, k: int) -> bool:
        """Is stop k visited (given what was seen at the stops before it)?"""
        if self.segments[k] != self._segment:
            self._segment = self.segments[k]
            self._limit, self._reached, self._run = {}, {1: 0, -1: 0}, {1: 0, -1: 0}
            self._seen = {1: False, -1: False}
        side = int(np.sign(self.offsets[k]))
        return side == 0 or abs(int(self.offsets[k])) <= self._limit.get(side, np.inf)

    def saw(self, k: int, usable: bool) -> None:
        """What visited stop k held (a usable rod or not)."""
        side, out = int(np.sign(self.offsets[k])), abs(int(self.offsets[k]))
        if side == 0:
            if usable:
                self._seen = {1: True, -1: True}
            return
        if out <= self._reached[side]:
            return  # only a stop farther out than any before counts
        self._reached[side] = out
        self._seen[side] |= usable
        self._run[side] = 0 if usable else self._run[side] + 1
        if self._seen[side] and self._run[side] >= OUT_OF_VIEW_STOPS:
            self._limit[side] = out


def visited_stops(segments, offsets, features) -> np.ndarray:
    """Which of the first len(features) stops a ``ViewCut`` sweep visited (features: what
    each held, None for no usable rod or not visited)."""
    cut, visited = ViewCut(segments, offsets), []
    for k, f in enumerate(features):
        visited.append(cut.visits(k))
        if visited[-1]:
            cut.saw(k, f is not None)
    return np.array(visited, dtype=bool)


def sweep_order(offsets) -> list[float]:
    """Yaw offsets in the order explored: 0 (or the smallest turn) first, then the positive
    turns outwards, then the negative ones outwards."""
    offsets = sorted(set(float(x) for x in offsets), key=abs)
    return [x for x in offsets if x >= 0] + [x for x in offsets if x < 0]


def curves(features: np.ndarray, basis_matrix: np.ndarray) -> np.ndarray:
    """Each feature vector's curve B s at the points of basis_matrix (N, n + 1), flattened
    and scaled so that the Euclidean distance of two rows is their RMS pixel distance."""
    F = np.asarray(features, dtype=float)
    pts = np.einsum("ij,kjd->kid", basis_matrix, F.reshape(len(F), -1, 2))
    return pts.reshape(len(F), -1) / np.sqrt(basis_matrix.shape[0])


@dataclass
class Atlas:
    """Explored entries in path order and what was derived from them (see module doc)."""

    poses: np.ndarray  # (K, 3) commanded x, y (m), yaw (rad), in path order
    features: np.ndarray  # (K, p), NaN where the frame held no usable rod
    curves: np.ndarray  # (K, M) of curves(): RMS pixel distances between rows
    spacing: float  # lattice step (m)
    yaw_spacing: float  # lattice step of yaw (rad); 0 with one yaw
    motion_units: np.ndarray  # (q,) metres (radians) per controller unit
    header: dict = field(default_factory=dict)
    segments: np.ndarray | None = None  # (K,) the stretch of path each entry is on (each
    # stretch begins from the rod at rest at its first pose); None: one path
    branch: np.ndarray = field(init=False)  # (K,) folds crossed since its stretch began
    jumps: np.ndarray = field(init=False)  # (K,) the feature step into each entry (px)
    spacing_px: float = field(init=False)  # median pixel distance between neighbours

    def __post_init__(self):
        self._thresholds = {}
        self.valid = np.all(np.isfinite(self.features), axis=1)
        if not self.valid.any():
            raise AtlasError("the atlas holds no entry with a usable rod")
        self._mark_branches()
        self._link()

    # -- folds along the path, and the graph ----------------------------------------
    def _mark_branches(self) -> None:
        """Folds along the path: a step of the features JUMP_FACTOR x the median step. A
        turn of the tool in place (one yaw layer to the next) is never a fold; the yaw
        steps' own jump (for neighbours across layers) is JUMP_FACTOR x their median
        shape change at the same x, y."""
        ok = np.flatnonzero(self.valid)
        if self.segments is None:
            self.segments = np.zeros(len(self.poses), int)
        steps = np.linalg.norm(np.diff(self.curves[ok], axis=0), axis=1)
        path_step = self.segments[ok[1:]] == self.segments[ok[:-1]]  # not a new segment
        turns = (np.abs(np.diff(self.poses[ok, 2])) > 1e-9) | ~path_step
        moves = steps[~turns] if (~turns).any() else steps
        self.jump_px = max(JUMP_FACTOR * float(np.median(moves)), JUMP_FLOOR_PX)
        self.yaw_jump_px = self.jump_px
        if self.yaw_spacing > 0:
            P = self.poses[ok]
            same_xy = np.hypot(*(P[:, None, :2] - P[None, :, :2]).transpose(2, 0, 1)) < 1e-6
            layer = np.abs(np.abs(P[:, None, 2] - P[None, :, 2]) - self.yaw_spacing) < 1e-6
            a, b = np.nonzero(same_xy & layer)
            if len(a):
                d = np.linalg.norm(self.curves[ok[a]] - self.curves[ok[b]], axis=1)
                self.yaw_jump_px = max(JUMP_FACTOR * float(np.median(d)), JUMP_FLOOR_PX)
        self.jumps = np.zeros(len(self.poses))
        self.jumps[ok[1:]] = steps
        fold = (steps > self.jump_px) & ~turns
        self.fold_into = np.zeros(len(self.poses), bool)
        self.fold_into[ok[1:]] = fold
        self.branch = np.full(len(self.poses), -1)
        for segment in np.unique(self.segments[ok]):
            on = ok[self.segments[ok] == segment]
            self.branch[on] = np.cumsum(self.fold_into[on])

    def _close(self, i: int, js: np.ndarray) -> np.ndarray:
        """Entries js whose shapes are within a jump of i's (no fold between): the x, y
        jump, plus the yaw jump where the yaw differs."""
        px = np.linalg.norm(self.curves[js] - self.curves[i], axis=1)
        turned = np.abs(self.poses[js, 2] - self.poses[i, 2]) > 1e-9
        xy = np.hypot(*(self.poses[js, :2] - self.poses[i, :2]).T) > 1e-6
        return px <= self.jump_px * xy + self.yaw_jump_px * turned + 1e-9

    def _pose_steps(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = np.hypot(*(b[..., :2] - a[..., :2]).T) / self.spacing
        if self.yaw_spacing > 0:
            d = np.hypot(d, (b[..., 2] - a[..., 2]) / self.yaw_spacing)
        return d

    def _link(self) -> None:
        ok = np.flatnonzero(self.valid)
        self.neighbours = [[] for _ in self.poses]  # both ways: no fold between them
        self.folds = [[] for _ in self.poses]  # one way: a fold the path crossed
        close = []
        for i in ok:
            steps = self._pose_steps(self.poses[i], self.poses[ok])
            px = np.linalg.norm(self.curves[ok] - self.curves[i], axis=1)
            near = (ok != i) & (steps <= NEIGHBOUR_STEPS) & self._close(i, ok)
            self.neighbours[i] = [(int(j), float(st)) for j, st in zip(ok[near], steps[near],
                                                                     strict=True)]  # fmt: skip
            close.extend(px[near & (np.abs(self.poses[ok, 2] - self.poses[i, 2]) < 1e-9)])
        for a, b in zip(ok[:-1], ok[1:], strict=True):
            if self.fold_into[b]:
                self.folds[a].append(
                    (int(b), float(self._pose_steps(self.poses[a], self.poses[b])))
                )
        self.spacing_px = float(np.median(close)) if close else self.jump_px

    # -- questions ------------------------------------------------------------------
    def commandable(self, yaw: float | None) -> np.ndarray:
        """Valid entries the servo can command: all, or those at `yaw` (an x, y servo)."""
        if yaw is None:
            return np.flatnonzero(self.valid)
        tol = 0.25 * self.yaw_spacing if self.yaw_spacing > 0 else np.radians(0.5)
        return np.flatnonzero(self.valid & (np.abs(self.poses[:, 2] - yaw) <= tol))

    def _local_fit(self, i: int, q: int, curve: np.ndarray, exclude=None):
        """Distance (px) of a curve from the plane of shapes tangent at entry i: the least-
        squares residual of c - c_i = J_c dr, J_c fitted on the entries within FIT_STEPS
        lattice steps whose shapes are within a jump of i's (q columns: x, y at i's yaw,
        or x, y and yaw) but those in `exclude` (indices), dr kept within FIT_STEPS:
        (residual, dr in lattice steps), or None with too few of them."""
        ok = self.valid.copy()
        if exclude is not None:
            ok[exclude] = False
        if q == 2:
            ok &= np.abs(self.poses[:, 2] - self.poses[i, 2]) < 1e-9
        ok &= self._pose_steps(self.poses[i], self.poses) <= FIT_STEPS
        ok[i] = False
        nb = np.flatnonzero(ok)
        nb = nb[self._close(i, nb)]
        if len(nb) < q + 1:
            return None
        dr = (self.poses[nb, :q] - self.poses[i, :q]) / self._step_units(q)
        if np.linalg.matrix_rank(dr) < q:
            return None
        Jc = np.linalg.lstsq(dr, self.curves[nb] - self.curves[i], rcond=None)[0].T
        step = np.linalg.lstsq(Jc, curve - self.curves[i], rcond=None)[0]
        size = np.linalg.norm(step)
        if size > FIT_STEPS:  # beyond the neighbourhood the plane was fitted on
            step *= FIT_STEPS / size
        return float(np.linalg.norm(curve - self.curves[i] - Jc @ step)), step

    def _step_units(self, q: int) -> np.ndarray:
        return np.array([self.spacing, self.spacing, self.yaw_spacing or 1.0])[:q]

    def model_distance(self, curve: np.ndarray, candidates: np.ndarray, q: int,
                       nearest: int = 6) -> tuple[np.ndarray, np.ndarray, list]:  # fmt: skip
        """The `nearest` candidates nearest the curve (nearest first), the curve's
        local-fit residual at each (inf where none could be fitted): how far the shape is
        from those the atlas spans there, and the fitted steps (None where none)."""
        d = np.linalg.norm(self.curves[candidates] - curve, axis=1)
        entries = candidates[np.argsort(d)[:nearest]]
        fits = [self._local_fit(int(i), q, curve) for i in entries]
        residuals = np.array([np.inf if f is None else f[0] for f in fits])
        return entries, residuals, [None if f is None else f[1] for f in fits]

    def threshold_px(self, q: int) -> float:
        """The verdict's threshold for a q-command servo, calibrated on the atlas itself:
        each entry is predicted from each neighbour's plane with that entry (and any
        other at its pose) left out (shapes the robot did reach, one lattice step away);
        a linear model's residual grows with the step squared and a target lies within
        about half a step of its nearest entry, so: REACH_FACTOR x a quarter of those
        residuals' 95th percentile, at least THRESHOLD_FLOOR_PX."""
        if q not in self._thresholds:
            residuals = []
            for j in np.flatnonzero(self.valid):
                # j left out, and its twins: another visit of j's pose (a ring's way back),
                # often the same shape, would predict it exactly
                twins = np.flatnonzero(np.all(np.abs(self.poses - self.poses[j]) < 1e-9, axis=1))
                for i, _ in self.neighbours[j]:
                    if q == 2 and abs(self.poses[i, 2] - self.poses[j, 2]) > 1e-9:
                        continue
                    if i in twins:
                        continue
                    fit = self._local_fit(i, q, self.curves[j], exclude=twins)
                    if fit is not None:
                        residuals.append(fit[0])
            if not residuals:
                raise AtlasError("the atlas is too sparse to calibrate its threshold")
            expected = float(np.percentile(residuals, 95)) / 4.0  # at half a step
            self._thresholds[q] = max(REACH_FACTOR * expected, THRESHOLD_FLOOR_PX)
        return self._thresholds[q]

    def _judge(self, curve: np.ndarray, candidates: np.ndarray, q: int):
        """(within the threshold, distance, entry, threshold, pose) of a curve among
        candidates; pose: where the entry's plane puts the curve (its pose plus the
        fitted step), None where no plane could be fitted."""
        entries, residuals, steps = self.model_distance(curve, candidates, q)
        threshold = self.threshold_px(q)
        within = np.flatnonzero(residuals <= threshold)  # nearest first
        best = int(within[0]) if len(within) else int(np.argmin(residuals))
        distance = float(residuals.min())
        if not np.isfinite(distance):  # no plane anywhere near: the raw distance
            distance = float(np.linalg.norm(self.curves[entries[0]] - curve))
        pose = None
        if steps[best] is not None:
            pose = self.poses[entries[best]].copy()
            pose[:q] += steps[best] * self._step_units(q)
        return len(within) > 0, distance, int(entries[best]), threshold, pose

    def verdict(self, target_curve: np.ndarray, yaw: float | None = None) -> Verdict:
        """Is a target (its curve, as a row of ``curves``) among the shapes explored? Its
        distance from the shapes the atlas spans near it (``model_distance``) against
        ``threshold_px``; `yaw`: the servo keeps the tool at it (q = 2), else q = 3.

        - ``reachable``: within the threshold of the shapes the servo can command (the
          entry: the nearest such; the pose: where its plane puts the target, the
          entry's pose plus the fitted step: on the benchmark's targets of seeds 3 and 4
          within 0.6-0.9 mm of the target's grip pose (median; 90 % within 2.5 mm) against
          12-13 mm for the entry's own pose; with yaw, seeds 0, 1, 5: 1.5 mm and 1.2 deg, 90 %
          within 8.9 mm and 11 deg);
        - ``unreachable`` (an x, y servo, an atlas with yaw layers): off those (beyond
          the threshold), and explained at least twice as well by the shapes of the tool
          turned (``_turned``: a turn of at least one yaw layer): a shape the robot makes
          only by turning the tool, which this servo cannot. (Measured with the atlas of
          ``--yaw -45 -30 -15 0 15 30 45`` over the wide sector, threshold 2.64 px, on the
          benchmark's 250 x, y targets and 84 turned tools of seeds 0, 1 (12 a class), 3
          and 4 (30): the x, y targets within 2.48 px, none with a turned explanation; the
          turned tools from 2.65 px, 82 of 84 explained at most half as far by the turned
          shapes. With a margin of twice the threshold, as before, 55 of 84 were refused);
        - ``unknown``: among neither (another branch the exploration did not visit, or a
          region it did not cover): no verdict; a run then servos as without an atlas.
        """
        candidates = self.commandable(yaw)
        if len(candidates) == 0:
            raise AtlasError("the atlas holds no entry at the servo's yaw: explored with "
                             "other tool yaws")  # fmt: skip
        q = 2 if yaw is not None or self.yaw_spacing == 0 else 3
        ok, distance, entry, threshold, pose = self._judge(target_curve, candidates, q)
        caveat = self.coarseness(q)
        if ok:
            return Verdict("reachable", distance, entry, threshold, pose=pose, caveat=caveat)
        if q == 2 and yaw is not None and self.yaw_spacing > 0:
            turned = self._turned(target_curve, yaw)
            if turned is not None and turned[0] <= distance / 2:
                _, entry3, turn = turned
                return Verdict("unreachable", distance, entry3, threshold, turn)
        return Verdict("unknown", distance, entry, threshold, caveat=caveat)

    def coarseness(self, q: int) -> str:
        """What this atlas cannot tell that a finer one can (empty: nothing): with one yaw
        layer, an x, y servo's target made by a turned tool is never refused (a 35 deg turn
        was judged reachable by the yaw-0 atlas and stalled at 7.5 px; four layers refused
        it); a lattice coarser than FINE_SPACING_M has a larger threshold."""
        notes = []
        if q == 2 and self.yaw_spacing == 0:
            notes.append("one yaw layer: a shape made by turning the tool is not told apart "
                         "(explore with --yaw layers, the default "
                         f"{' '.join(f'{y:g}' for y in DEFAULT_YAWS_DEG)})")  # fmt: skip
        if self.spacing > FINE_SPACING_M * (1 + 1e-9):
            notes.append(f"a coarse lattice ({self.spacing:g} m against {FINE_SPACING_M:g}): "
                         f"its threshold {self.threshold_px(q):.1f} px lets through shapes "
                         "a finer atlas may refuse")  # fmt: skip
        return "; ".join(notes)

    def _turned(self, curve: np.ndarray, yaw: float, nearest: int = 20):
        """(residual, entry, turn) of the best explanation of a curve among the shapes of
        the tool turned (q = 3 planes at its `nearest` entries; the turn: the entry's yaw
        plus the plane's yaw step, from `yaw`), or None if that is not a turn of at least
        MIN_TURN_LAYERS yaw layers."""
        entries, residuals, steps = self.model_distance(curve, self.commandable(None), 3,
                                                        nearest)  # fmt: skip
        b = int(np.argmin(residuals))
        if not np.isfinite(residuals[b]):
            return None
        turn = float(self.poses[entries[b], 2] + steps[b][2] * self.yaw_spacing - yaw)
        if abs(turn) < MIN_TURN_LAYERS * self.yaw_spacing:
            return None
        return float(residuals[b]), int(entries[b]), turn

    def locate(self, pose: np.ndarray, curve: np.ndarray | None, allowed=None) -> int:
        """The entry the robot is at: of the entries nearest its pose (within a step of the
        nearest; among `allowed` if given), the one whose shape is nearest the one seen
        (the branch it is on); with no curve (none seen), the one nearest the pose."""
        steps = self._pose_steps(np.asarray(pose, dtype=float), self.poses)
        ok = self.valid.copy()
        if allowed is not None:
            ok &= np.isin(np.arange(len(ok)), list(allowed))
        if not ok.any():
            raise AtlasError("the atlas holds no entry the servo can command")
        if curve is None:
            return int(np.flatnonzero(ok)[np.argmin(steps[ok])])
        near = np.flatnonzero(ok & (steps <= steps[ok].min() + 1.0))
        return int(near[np.argmin(np.linalg.norm(self.curves[near] - curve, axis=1))])

    def route(self, start: int, goal: int, allowed=None) -> list[int]:
        """Entries (start .. goal) along the shortest path through neighbours (and the
        folds the exploration crossed, one way), through `allowed` entries only if given;
        raises AtlasError when the goal cannot be reached from the start."""
        dist, prev, heap = {start: 0.0}, {}, [(0.0, start)]
        while heap:
            d, i = heapq.heappop(heap)
            if i == goal:
                break
            if d > dist.get(i, np.inf):
                continue
            for j, cost in self.neighbours[i] + self.folds[i]:
                if allowed is not None and j not in allowed:
                    continue
                if d + cost < dist.get(j, np.inf):
                    dist[j], prev[j] = d + cost, i
                    heapq.heappush(heap, (d + cost, j))
        if goal not in dist:
            raise AtlasError(f"atlas entry {goal} cannot be reached from entry {start} "
                             "through the explored shapes")  # fmt: skip
        path = [goal]
        while path[-1] != start:
            path.append(prev[path[-1]])
        return path[::-1]

    def jacobian(self, i: int, q: int) -> np.ndarray:
        """Finite-difference J (p, q) at entry i, pixels per motion unit: least squares
        ds = J dr over its neighbours (no fold between: the same branch; q = 2: x, y, the
        neighbours at its yaw; q = 3 adds yaw)."""
        nb = [j for j, _ in self.neighbours[i]
              if q == 3 or abs(self.poses[j, 2] - self.poses[i, 2]) < 1e-9]  # fmt: skip
        dr = (self.poses[nb, :q] - self.poses[i, :q]) / self.motion_units[:q]
        ds = self.features[nb] - self.features[i]
        if len(nb) < q or np.linalg.matrix_rank(dr) < q:
            raise AtlasError(f"atlas entry {i}: too few neighbours ({len(nb)}) for a "
                             f"{q}-column Jacobian")  # fmt: skip
        return np.linalg.lstsq(dr, ds, rcond=None)[0].T

    # -- file ------------------------------------------------------------------------
    def save(self, path: Path) -> None:
        """NPZ of the entries with the JSON header inside (one file, written whole)."""
        header = {**self.header, "format": FORMAT, "spacing": self.spacing,
                  "yaw_spacing": self.yaw_spacing, "entries": int(len(self.poses)),
                  "valid": int(self.valid.sum()), "branches": int(self.branch.max() + 1),
                  "spacing_px": self.spacing_px}  # fmt: skip
        self.header = header
        np.savez(path, poses=self.poses, features=self.features, curves=self.curves,
                 motion_units=self.motion_units, segments=self.segments,
                 header=json.dumps(header))  # fmt: skip


@dataclass(frozen=True)
class Verdict:
    kind: str  # reachable, unreachable or unknown (Atlas.verdict)
    distance_px: float  # from the shapes the servo can command (their local planes)
    entry: int  # the nearest of them (reachable), the turned tool's (unreachable)
    threshold_px: float
    turn: float = 0.0  # rad: the tool's turn that makes the shape (unreachable)
    pose: np.ndarray | None = None  # where the entry's plane puts the target (reachable)
    caveat: str = ""  # why a "reachable" or "unknown" of this atlas may be one a finer
    # atlas refuses (one yaw layer, a coarse lattice); empty when none

    @property
    def reachable(self) -> bool:
        return self.kind == "reachable"


def load_atlas(path: Path) -> Atlas:
    """An atlas file; AtlasError names a missing, foreign or truncated one."""
    path = Path(path)
    if not path.is_file():
        raise AtlasError(f"atlas {path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as data:
            header = json.loads(str(data["header"]))
            arrays = {k: np.array(data[k]) for k in ("poses", "features", "curves",
                                                     "motion_units")}  # fmt: skip
            segments = np.array(data["segments"]) if "segments" in data.files else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise AtlasError(f"atlas {path}: not an atlas file, or truncated ({e})") from e
    check_schema(path, header, arrays, segments)
    return Atlas(arrays["poses"], arrays["features"], arrays["curves"], header["spacing"],
                 header["yaw_spacing"], arrays["motion_units"], header, segments)  # fmt: skip


HEADER_SCHEMA = {  # key: (type(s), what it must be)
    "format": (str, f"the string {FORMAT!r}"),
    "spacing": ((int, float), "the lattice step in metres, > 0"),
    "yaw_spacing": ((int, float), "the yaw lattice step in radians, >= 0"),
    "hashes": (dict, "the scenario sections' hashes (an object of strings)"),
}
"""The header keys every atlas needs, their types and meaning (``save`` writes more:
entries, valid, branches, spacing_px, skipped and the exploration's figures)."""


def check_schema(path, header, arrays: dict, segments) -> None:
    """Raise AtlasError naming the file and the first thing in it that is not an atlas of
    FORMAT: the header (a JSON object with HEADER_SCHEMA's keys and types), then each
    array's shape against the others (K entries: poses (K, 3) finite, features (K, p),
    curves (K, M) finite, motion_units (q,) finite and positive, segments (K,) whole)."""

    def bad(what: str):
        return AtlasError(f"atlas {path}: {what}")

    if not isinstance(header, dict):
        raise bad(f"its header is {type(header).__name__}, not a JSON object")
    made = header.get("format")
    if isinstance(made, str) and made.startswith("drake_rodservo atlas ") and made != FORMAT:
        rebuild = f"`rodservo explore --out {path} --force` (with the scenario it was made for)"
        raise bad(f"format {made!r}, this program reads {FORMAT!r}: rebuild it with {rebuild}")
    for key, (kind, meaning) in HEADER_SCHEMA.items():
        if key not in header:
            raise bad(f"its header has no {key!r} ({meaning})")
        value = header[key]
        if not isinstance(value, kind) or isinstance(value, bool):
            raise bad(f"header {key!r} is {value!r}, expected {meaning}")
    if made != FORMAT:
        raise bad(f"format {made!r}, expected {FORMAT!r}")
    if not (math.isfinite(header["spacing"]) and header["spacing"] > 0):
        raise bad(f"header 'spacing' is {header['spacing']!r}, expected a step > 0")
    if not (math.isfinite(header["yaw_spacing"]) and header["yaw_spacing"] >= 0):
        raise bad(f"header 'yaw_spacing' is {header['yaw_spacing']!r}, expected >= 0")
    if not all(isinstance(v, str) for v in header["hashes"].values()):
        raise bad("header 'hashes' holds a value that is not a string")
    poses, features, curves_ = arrays["poses"], arrays["features"], arrays["curves"]
    units = arrays["motion_units"]
    for name, a, ndim in (("poses", poses, 2), ("features", features, 2), ("curves", curves_, 2),
                          ("motion_units", units, 1)):  # fmt: skip
        if a.ndim != ndim or not np.issubdtype(a.dtype, np.number):
            raise bad(
                f"{name} has shape {a.shape} ({a.dtype}), expected a {ndim}-D array of numbers"
            )
    k = len(poses)
    if k == 0:
        raise bad("it holds no entry")
    if poses.shape[1] != 3:
        raise bad(f"poses has shape {poses.shape}, expected ({k}, 3): x, y, yaw")
    if not np.isfinite(poses).all():
        raise bad(
            f"poses holds NaN or infinite values (row {np.nonzero(~np.isfinite(poses))[0][0]})"
        )
    for name, a in (("features", features), ("curves", curves_)):
        if len(a) != k or a.shape[1] == 0:
            raise bad(f"{name} has shape {a.shape}, expected {k} rows (one per pose) of at "
                      "least one column (truncated?)")  # fmt: skip
    if features.shape[1] < 2:
        raise bad(f"features has {features.shape[1]} columns, expected 2 (n + 1) >= 2")
    valid = np.all(np.isfinite(features), axis=1)
    if not np.isfinite(curves_[valid]).all():
        raise bad("curves holds NaN or infinite values where the features are usable")
    if units.shape not in ((2,), (3,)) or not np.all(np.isfinite(units) & (units > 0)):
        raise bad(f"motion_units is {units.tolist()}, expected 2 or 3 positive numbers")
    if segments is not None:
        if segments.shape != (k,) or not np.isfinite(segments).all():
            raise bad(f"segments has shape {segments.shape}, expected ({k},), one per pose")
        if np.any(segments != np.round(segments)) or np.any(segments < 0):
            raise bad("segments holds values that are not whole numbers >= 0")


def section_hashes(sections: dict[str, str]) -> dict[str, str]:
    """A short hash of each scenario section's text (what an atlas depends on)."""
    return {k: hashlib.sha256(v.encode()).hexdigest()[:16] for k, v in sections.items()}


def _differences(made, mine, prefix: str) -> list[str]:
    """'key: atlas A, here B' for each key whose value differs (nested, dotted)."""
    if isinstance(made, dict) and isinstance(mine, dict):
        out = []
        for key in sorted(set(made) | set(mine)):
            out += _differences(made.get(key), mine.get(key), f"{prefix}.{key}")
        return out
    return [] if made == mine else [f"{prefix}: atlas {made!r}, this scenario {mine!r}"]


def check_made_for(atlas: Atlas, hashes: dict[str, str], path, sections: dict | None = None):
    """Raise AtlasError naming the sections in which the atlas' scenario differs and, where
    the atlas keeps their values (``sections`` in its header, and given here), each setting
    that differs with both values. Every one of them matters: each changes the shapes the
    camera sees at a pose (rod, camera, perception, features, plant, occluders, the robot
    but its start, the models drawn)."""
    made = atlas.header.get("hashes", {})
    differ = [k for k in hashes if made.get(k) != hashes[k]]
    if not differ:
        return
    kept = atlas.header.get("sections") or {}
    detail = []
    for k in differ:
        if k in kept and sections is not None and k in sections:
            detail += _differences(kept[k], sections[k], k)
    what = ", ".join(differ[:-1]) + (" and " if len(differ) > 1 else "") + differ[-1]
    verb = (
        "differs" if len(differ) == 1 and not what.endswith("s") else "differ"
    )  # models, occluders
    named = f": {'; '.join(detail[:6])}" + (" ..." if len(detail) > 6 else "") if detail else ""
    raise AtlasError(f"atlas {path}: made for another scenario: its {what} {verb}{named} "
                     "(explore this scenario: rodservo explore --scenario FILE)")  # fmt: skip


def explore(poses, see, spacing: float, yaw_spacing: float, motion_units, basis_matrix,
            header: dict | None = None, seen=None, on_entry=None, segments=None,
            offsets=None) -> Atlas:  # fmt: skip
    """Drive through `poses` in order and keep what is seen: `see(pose)` moves the grip
    there and returns the features (None: no usable rod in that frame). With `offsets`
    (``ring_sweeps``'), a sweep turns back where the rod leaves the view (``ViewCut``):
    the stops beyond are not visited, and not in the atlas (``header["skipped"]``).
    `seen`: what the first stops held, already explored (None: no usable rod, or not
    visited; a resumed exploration: `see` is then first called at the next visited stop,
    having driven the path up to it). `on_entry(k, features)` after each stop, visited or
    not (to save progress)."""
    poses = np.asarray(poses, dtype=float)
    segments = np.zeros(len(poses), int) if segments is None else np.asarray(segments)
    # no offsets: every stop at its ring's middle, so the cut visits them all
    cut = ViewCut(segments, np.zeros(len(poses), int) if offsets is None else offsets)
    features, visited = list(seen or []), np.zeros(len(poses), dtype=bool)
    for k in range(len(poses)):
        visited[k] = cut.visits(k)
        if k >= len(features):
            s = see(poses[k]) if visited[k] else None
            features.append(None if s is None else np.asarray(s, dtype=float))
            if on_entry is not None:
                on_entry(k, features[-1])
        if visited[k]:
            cut.saw(k, features[k] is not None)
    p = next((len(f) for f in features if f is not None), None)
    if p is None:
        raise AtlasError("no frame of the exploration held a usable rod")
    F = np.array([np.full(p, np.nan) if f is None else f for f in features])[visited]
    C = np.full((len(F), basis_matrix.shape[0] * 2), np.nan)
    ok = np.all(np.isfinite(F), axis=1)
    C[ok] = curves(F[ok], basis_matrix)
    header = {**(header or {}), "skipped": int((~visited).sum())}
    return Atlas(poses[visited], F, C, spacing, yaw_spacing,
                 np.asarray(motion_units, float), header, segments[visited])  # fmt: skip
