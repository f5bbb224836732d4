"""The atlas core (no pydrake) on a fake rod with two branches: folds found along the
exploration path, the verdict, guidance onto the right branch, the finite-difference J."""

import numpy as np
import pytest

from drake_rodservo.core.atlas import (
    THRESHOLD_FLOOR_PX,
    AtlasError,
    check_made_for,
    curves,
    explore,
    load_atlas,
    sector_lattice,
)
from drake_rodservo.core.features import FeatureBasis

BASIS = FeatureBasis("bspline", 8)
B = BASIS.matrix(np.linspace(0, 1, 50))
UNITS = np.array([1e-3, 1e-3, 1e-2])
CLAMP, TANGENT = np.array([0.55, -0.30]), np.pi / 2


class TwoBranchRod:
    """Features linear in the pose (pixels per motion unit A), plus a fold: the rod snaps
    to its second branch (its shapes moved by 40 px) once x passes 0.58 and back only
    below 0.52 (hysteresis); between them both branches exist."""

    def __init__(self, seed=0):
        rng = np.random.default_rng(seed)
        self.A = rng.normal(0.0, 0.3, (BASIS.size, 3)) * [1.0, 1.0, 3.0]
        self.s0 = rng.normal(300.0, 50.0, BASIS.size)
        self.offset = np.tile([40.0, 0.0], BASIS.size // 2)
        self.snapped = False

    def on(self, pose, snapped: bool) -> np.ndarray:
        r = (np.asarray(pose) - [0.55, 0.0, 0.0]) / UNITS
        return self.s0 + self.A @ r + (self.offset if snapped else 0.0)

    def see(self, pose) -> np.ndarray:
        x = pose[0]
        self.snapped = bool(x > 0.58 or (self.snapped and x > 0.52))
        return self.on(pose, self.snapped)


def _atlas(rod=None, yaws=(0.0,), spacing=0.02):
    rod = rod or TwoBranchRod()
    poses = sector_lattice(CLAMP, TANGENT, (0.20, 0.36), 0.5, spacing, yaws)
    yaw_step = float(np.diff(yaws)[0]) if len(yaws) > 1 else 0.0
    return explore(poses, rod.see, spacing, yaw_step, UNITS, B), rod


def test_the_serpentine_lattice_is_one_continuous_path():
    poses = sector_lattice(CLAMP, TANGENT, (0.16, 0.45), 0.7, 0.03, np.radians([0, 15]))
    steps = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    assert steps.max() <= 0.0301  # never more than a spacing between stops
    radii = np.hypot(*(poses[:, :2] - CLAMP).T)
    assert radii.min() >= 0.16 - 1e-9 and radii.max() <= 0.45 + 1e-9
    assert set(np.round(np.degrees(poses[:, 2]))) == {0.0, 15.0}


def test_the_folds_crossed_along_the_path_split_it_into_branches():
    atlas, rod = _atlas()
    assert atlas.branch.max() >= 1  # the path crossed the fold
    jumps = np.flatnonzero(atlas.jumps > atlas.jump_px)
    assert len(jumps) == atlas.branch.max()
    # every jump is where the fake snapped (x past 0.58) or snapped back (below 0.52)
    for k in jumps:
        before, after = atlas.poses[k - 1, 0], atlas.poses[k, 0]
        assert (before <= 0.58 < after) or (before >= 0.52 > after), (before, after)
    # an entry's neighbours are on its physical branch: their shapes within the jump
    i = int(np.flatnonzero(atlas.valid)[0])
    assert all(np.linalg.norm(atlas.curves[j] - atlas.curves[i]) <= atlas.jump_px
               for j, _ in atlas.neighbours[i])  # fmt: skip


def test_a_target_on_either_branch_is_reachable_and_a_foreign_one_is_refused():
    atlas, rod = _atlas()
    pose = np.array([0.56, 0.0, 0.0])  # inside the hysteresis band: both branches exist
    pose[1] = CLAMP[1] + np.sqrt(0.28**2 - (pose[0] - CLAMP[0]) ** 2)
    for snapped in (False, True):
        target = curves(rod.on(pose, snapped)[None], B)[0]
        v = atlas.verdict(target, yaw=0.0)
        assert v.reachable and v.distance_px < atlas.threshold_px(2)
        entry = atlas.features[v.entry]
        # the nearest entry is on the target's branch (the other is 40 px away)
        assert np.linalg.norm(curves(entry[None], B)[0] - target) < 10.0
        # its plane puts the target at the target's pose (the fake is linear on a branch),
        # nearer than the entry itself is
        assert np.hypot(*(v.pose[:2] - pose[:2])) < 1e-6 and v.pose[2] == 0.0
        assert np.hypot(*(atlas.poses[v.entry, :2] - pose[:2])) > 1e-3
    foreign = curves((rod.on(pose, False) + np.tile([0.0, 25.0], BASIS.size // 2))[None], B)[0]
    v = atlas.verdict(foreign, yaw=0.0)
    assert v.kind == "unknown" and v.distance_px > atlas.threshold_px(2)  # no yaw layers
    assert atlas.threshold_px(2) < 25.0  # calibrated on the atlas, far below a fold


def test_guidance_along_the_atlas_lands_on_the_targets_branch():
    atlas, rod = _atlas()
    pose = np.array([0.56, CLAMP[1] + np.sqrt(0.28**2 - 0.01**2), 0.0])
    target = curves(rod.on(pose, True)[None], B)[0]  # on the snapped branch
    goal = atlas.verdict(target, yaw=0.0).entry
    assert 0.52 < atlas.poses[goal, 0] < 0.58  # in the band where both branches exist
    start_pose = atlas.poses[np.argmin(atlas.poses[:, 0])]  # x < 0.52: unsnapped
    robot = TwoBranchRod()
    start = atlas.locate(start_pose, curves(robot.see(start_pose)[None], B)[0])
    assert not robot.snapped
    # with no rod seen, by the pose alone: an entry at that pose
    blind = atlas.locate(start_pose + [0.004, 0.0, 0.0], None)
    assert np.allclose(atlas.poses[blind], start_pose)
    route = atlas.route(start, goal)
    for k in route:
        seen = robot.see(atlas.poses[k])
    assert robot.snapped  # driven along the atlas, the rod is on the target's branch
    assert np.allclose(seen, atlas.features[goal])
    straight = TwoBranchRod()  # straight to the goal pose instead: the other branch
    straight.see(start_pose)
    assert not np.allclose(straight.see(atlas.poses[goal]), atlas.features[goal])


def test_the_atlas_jacobian_is_the_fakes():
    atlas, rod = _atlas(yaws=np.radians([-4.0, 0.0, 4.0]))  # yaw steps far below the fold
    checked = 0
    x = atlas.poses[:, 0]
    one_branch = (x < 0.49) | (x > 0.61)  # away from the band where both branches exist
    for i in np.flatnonzero(atlas.valid & one_branch)[::10]:
        if len(atlas.neighbours[i]) >= 4:
            assert np.allclose(atlas.jacobian(int(i), 3), rod.A, atol=1e-6)
            assert np.allclose(atlas.jacobian(int(i), 2), rod.A[:, :2], atol=1e-6)
            checked += 1
    assert checked >= 5


def test_an_x_y_servo_is_judged_only_on_its_own_yaw():
    atlas, rod = _atlas(yaws=np.radians([0.0, 20.0]))
    turned = atlas.poses[np.flatnonzero(np.isclose(atlas.poses[:, 2], np.radians(20)))[40]]
    target = curves(atlas.features[atlas.locate(turned, curves(rod.on(turned, rod.snapped)[None],
                                                                B)[0])][None], B)[0]  # fmt: skip
    assert atlas.verdict(target).reachable  # with the tool turned (q = 3)
    v = atlas.verdict(target, yaw=0.0)  # an x, y servo cannot turn it
    assert v.kind == "unreachable" and np.isclose(np.degrees(v.turn), 20.0)


def test_a_coarse_atlas_says_what_it_cannot_tell(monkeypatch):
    """Issue 34.7: the same turned-tool target, judged by a one-layer atlas and by one with
    a turned layer: the first cannot refuse it and must say so with its verdict."""
    layered, rod = _atlas(yaws=np.radians([0.0, 20.0]))
    flat, _ = _atlas()
    turned = layered.poses[np.flatnonzero(np.isclose(layered.poses[:, 2], np.radians(20)))[40]]
    target = curves(rod.on(turned, rod.snapped)[None], B)[0]
    refused = layered.verdict(target, yaw=0.0)
    assert refused.kind == "unreachable" and refused.caveat == ""
    coarse = flat.verdict(target, yaw=0.0)
    assert coarse.kind != "unreachable"  # one layer: no turned shape to explain it
    assert coarse.caveat.startswith("one yaw layer: a shape made by turning the tool")
    assert "-30 -15 0 15 30" in coarse.caveat
    # a lattice coarser than explore's default says so too, with its threshold
    sparse, _ = _atlas(yaws=np.radians([0.0, 20.0]), spacing=0.04)
    at_start = sparse.verdict(sparse.curves[int(np.flatnonzero(sparse.valid)[3])], yaw=0.0)
    assert at_start.reachable and at_start.caveat.startswith(
        "a coarse lattice (0.04 m against 0.03): its threshold")  # fmt: skip


def test_an_atlas_file_round_trips_and_bad_files_are_named(tmp_path):
    atlas, _ = _atlas()
    atlas.header["hashes"] = {"rod": "aa", "camera": "bb"}
    path = tmp_path / "a.npz"
    atlas.save(path)
    again = load_atlas(path)
    assert np.array_equal(again.branch, atlas.branch) and again.spacing_px == atlas.spacing_px
    check_made_for(again, {"rod": "aa", "camera": "bb"}, path)
    with pytest.raises(AtlasError, match="its camera differ"):
        check_made_for(again, {"rod": "aa", "camera": "cc"}, path)
    with pytest.raises(AtlasError, match="no such file"):
        load_atlas(tmp_path / "none.npz")
    path.write_bytes(path.read_bytes()[:200])
    with pytest.raises(AtlasError, match="truncated"):
        load_atlas(path)
    (tmp_path / "x.npz").write_text("hello")
    with pytest.raises(AtlasError, match="not an atlas"):
        load_atlas(tmp_path / "x.npz")


def test_the_sweep_back_sees_both_sides_of_a_hysteresis():
    from drake_rodservo.core.atlas import sweep_order

    assert sweep_order([-30, 15, 0, -15, 30]) == [0.0, 15.0, 30.0, -15.0, -30.0]
    poses = sector_lattice(CLAMP, TANGENT, (0.20, 0.36), 0.5, 0.02)
    half = (len(poses) + 1) // 2
    assert np.allclose(poses[:half], poses[half - 1 :][::-1])  # there and back
    rod = TwoBranchRod()
    atlas = explore(poses, rod.see, 0.02, 0.0, UNITS, B)
    band = np.flatnonzero((atlas.poses[:, 0] > 0.53) & (atlas.poses[:, 0] < 0.57))
    snapped = [np.allclose(atlas.features[i], rod.on(atlas.poses[i], True)) for i in band]
    # a pose of the band seen on both branches (once each way)
    poses_seen = {tuple(np.round(atlas.poses[i], 6)): set() for i in band}
    for i, sn in zip(band, snapped, strict=True):
        poses_seen[tuple(np.round(atlas.poses[i], 6))].add(sn)
    assert any(len(v) == 2 for v in poses_seen.values())


def test_ring_sweeps_go_from_the_middle_out_across_and_back():
    from drake_rodservo.core.atlas import ring_sweeps

    poses, segments, offsets = ring_sweeps(CLAMP, TANGENT, (0.16, 0.45), 0.7, 0.03,
                                           np.radians([0, 15]))  # fmt: skip
    assert segments.max() + 1 == 2 * 10  # ten rings, two yaws
    for k in np.unique(segments):
        ring, offset = poses[segments == k], offsets[segments == k]
        assert offset[0] == 0 and offset[-1] == 0 and np.all(np.abs(np.diff(offset)) == 1)
        angle_step = np.diff(np.arctan2(*(ring[:2, 1::-1] - CLAMP[::-1]).T))[0]
        assert np.allclose(np.arctan2(*(ring[:, 1::-1] - CLAMP[::-1]).T),
                           TANGENT + offset * angle_step, atol=0.5 * abs(angle_step))  # fmt: skip
        radius = np.hypot(*(ring[:, :2] - CLAMP).T)
        assert np.allclose(radius, radius[0]) and np.allclose(ring[:, 2], ring[0, 2])
        _, visits = np.unique(np.round(ring, 9), axis=0, return_counts=True)
        # the ends once, the middle three times (start, crossing, end), the others twice
        assert sorted(visits) == [1, 1] + [2] * (len(visits) - 3) + [3]
        angle = np.arctan2(*(ring[:, 1::-1] - CLAMP[::-1]).T)
        ends = [int(np.argmax(angle)), int(np.argmin(angle))]
        step = np.ptp(angle) / (len(visits) - 1)
        assert abs(angle[0] - TANGENT) <= 0.5 * step + 1e-9  # from the middle
        assert ends[0] < ends[1] and np.allclose(ring[0], ring[-1])  # one end, the other, back
        assert np.linalg.norm(np.diff(ring[:, :2], axis=0), axis=1).max() <= 0.0301


def test_the_threshold_is_not_lowered_by_a_second_visit_of_each_stop():
    """Visiting every stop twice (as a ring's way back does) with the same shapes
    must not calibrate a tighter threshold: an entry's twin would predict it exactly."""
    rod = TwoBranchRod(seed=3)
    bend = np.random.default_rng(4).normal(0.0, 0.05, BASIS.size)

    def see(pose):  # one branch, curved in x (a linear fake would fit exactly)
        return rod.on(pose, False) + bend * ((pose[0] - 0.55) / UNITS[0]) ** 2

    rod.see = see
    poses = sector_lattice(CLAMP, TANGENT, (0.20, 0.36), 0.5, 0.02, back=False)
    once = explore(poses, rod.see, 0.02, 0.0, UNITS, B)
    twice = explore(np.vstack([poses, poses]), rod.see, 0.02, 0.0, UNITS, B,
                    segments=np.r_[np.zeros(len(poses)), np.ones(len(poses))])  # fmt: skip
    # measured: 2.12 once, 2.16 twice; 1.98 twice with only the entry itself left out
    assert twice.threshold_px(2) == pytest.approx(once.threshold_px(2), rel=0.03)
    assert twice.threshold_px(2) > THRESHOLD_FLOOR_PX  # a real residual, not the floor


def test_a_sweep_turns_back_where_the_rod_leaves_the_view():
    """ViewCut: out of view past an angle on one side, the sweep stops going out there
    after OUT_OF_VIEW_STOPS stops it could not see, keeps the other side whole, and the
    path stays continuous (no jump between consecutive stops visited)."""
    from drake_rodservo.core.atlas import OUT_OF_VIEW_STOPS, ring_sweeps, visited_stops

    rod = TwoBranchRod(seed=5)
    poses, segments, offsets = ring_sweeps(CLAMP, TANGENT, (0.20, 0.36), 1.2, 0.03)
    angle = np.arctan2(*(poses[:, 1::-1] - CLAMP[::-1]).T) - TANGENT
    edge = -0.3  # rad: the camera sees nothing on this side beyond it
    calls = []

    def see(pose):
        calls.append(pose)
        a = np.arctan2(pose[1] - CLAMP[1], pose[0] - CLAMP[0]) - TANGENT
        return None if a < edge else rod.on(pose, False)

    atlas = explore(poses, see, 0.03, 0.0, UNITS, B, segments=segments, offsets=offsets)
    assert len(calls) == len(atlas.poses) == len(poses) - atlas.header["skipped"]
    assert atlas.header["skipped"] > 0
    seen_angles = np.arctan2(*(atlas.poses[:, 1::-1] - CLAMP[::-1]).T) - TANGENT
    for k in np.unique(segments):
        step = 0.03 / np.hypot(*(poses[segments == k][0, :2] - CLAMP))
        ring = seen_angles[atlas.segments == k]
        # the seen side whole; the other side up to OUT_OF_VIEW_STOPS steps past the edge
        assert ring.max() == pytest.approx(angle[segments == k].max())
        assert edge - (OUT_OF_VIEW_STOPS + 1) * step <= ring.min() < edge
        on = atlas.poses[atlas.segments == k]
        assert np.linalg.norm(np.diff(on[:, :2], axis=0), axis=1).max() <= 0.0301
    held = [None if a < edge else 1 for a in angle]
    visited = visited_stops(segments, offsets, held)
    assert np.array_equal(poses[visited], atlas.poses)  # the same cut from what was seen
    # the rod hidden about the middle and seen only beyond 0.4 rad: that side is swept
    # until it leaves the view again (past 1.0 rad), the side never seen whole
    held = [1 if 0.4 < a < 1.0 else None for a in angle]
    visited = visited_stops(segments, offsets, held)
    for k in np.unique(segments):
        on = segments == k
        assert angle[on & visited].min() == pytest.approx(angle[on].min())  # never seen
        beyond = on & (angle > 1.0)
        if beyond.any():  # seen, then out of view past 1.0: cut within OUT_OF_VIEW_STOPS
            assert (beyond & visited).sum() <= 2 * OUT_OF_VIEW_STOPS
