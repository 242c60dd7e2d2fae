"""3D recovery: a track's boxes back to its points, the cylinder fit, flange cuts and fusion."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from slicetrack.datasets.pointcloud import PointCloud
from slicetrack.detection.mdp import Track
from slicetrack.detection.recovery import Recovered, RecoveryParams, flange_breaks, recover_boxes, recover_tracks
from slicetrack.geometry.cylinder_fit import fit_cylinder
from slicetrack.geometry.sampling import cylinder_surface
from slicetrack.slicing.params import SliceParams
from slicetrack.slicing.slicer import between_slices, slice_cloud


def gt_track(result, xyz, owner, tid, *, variant=False):
    """The track a perfect tracker would give: per frame the extent of the owner's points (MOT box)."""
    m = result.mapping
    frames, boxes = [], []
    for f in range(1, m.frames + 1):
        idx = result.indices[result.offsets[f - 1]:result.offsets[f]]
        idx = idx[owner[idx] == tid]
        if len(idx) < 5:
            continue
        p = xyz[idx].astype(np.float64)
        col = np.floor((p @ m.u - m.a_min) / m.pixel)
        row = np.floor((m.b_max - p @ m.v) / m.pixel)
        frames.append(f)
        boxes.append((col.min() + 1, row.min() + 1, col.max() - col.min() + 1, row.max() - row.min() + 1))
    n = len(frames)
    return Track(tid, variant, np.array(frames), np.array(boxes, float), np.full(n, 0.9), np.ones(n, bool), None)


def angle_deg(a, b):
    return np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)) / np.linalg.norm(a) / np.linalg.norm(b)))))


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(4)
    origin = np.array([500_000.0, 4_000_000.0, 100.0])        # UTM-like offsets: outputs must come back
    cyls = [((1.0, 1.0, 0.2), (1.0, 1.0, 2.8), 0.06),          # vertical
            ((2.0, 1.0, 0.3), (2.6, 1.4, 2.6), 0.10),          # oblique, 16 degrees off z (invariant)
            ((0.3, 2.5, 1.5), (3.5, 2.5, 1.5), 0.08)]          # horizontal (variant in z slices)
    pts, owner = [], []
    for k, (a, b, r) in enumerate(cyls, start=1):
        p = cylinder_surface(a, b, r, 6000.0, rng)
        p += rng.normal(0, 0.01 * r, p.shape)                  # 1 % noise
        pts.append(p)
        owner.append(np.full(len(p), k))
    clutter = rng.uniform((0, 0, 0), (4, 3, 3), (3000, 3))     # scattered outliers
    pts.append(clutter)
    owner.append(np.zeros(len(clutter), int))
    xyz = np.concatenate(pts).astype(np.float32)
    cloud = PointCloud(xyz, origin=origin)
    result = slice_cloud(cloud, params=SliceParams())
    return cloud, result, np.concatenate(owner), cyls


def test_recovery_gets_axis_within_a_degree_and_radius_within_5_percent(scene):
    cloud, result, owner, cyls = scene
    tracks = [gt_track(result, cloud.xyz, owner, k, variant=(k == 3)) for k in (1, 2, 3)]
    assert all(len(t.frames) >= 2 for t in tracks)
    rec = recover_tracks(tracks, cloud.xyz, cloud.origin, result.mapping, result.offsets, result.indices)
    assert len(rec.cylinders) == 3 and not rec.failures
    for c in rec.cylinders:
        tid = [t for t, cid in rec.cylinder_of_track.items() if cid == c.id][0]
        a, b, r = cyls[tid - 1]
        axis = np.subtract(b, a)
        assert angle_deg(c.p1 - c.p0, axis) < 1.0, (tid, c)
        assert abs(c.radius - r) / r < 0.05, (tid, c.radius, r)
        # in the input's coordinates, on the true axis
        mid = (np.asarray(c.p0) + np.asarray(c.p1)) / 2 - cloud.origin
        v = mid - np.asarray(a)
        off = np.linalg.norm(v - (v @ axis) / (axis @ axis) * axis)
        assert off < 0.5 * r
        assert c.orientation == ("variant" if tid == 3 else "invariant")
    # per-point labels: most of each cylinder's own points carry its label, clutter rarely does
    for tid, cid in rec.cylinder_of_track.items():
        own = owner == tid
        assert (rec.labels[own] == cid).mean() > 0.5
    assert (rec.labels[owner == 0] > 0).mean() < 0.05


def test_a_degenerate_track_is_a_returned_failure(scene):
    cloud, result, owner, _ = scene
    t = gt_track(result, cloud.xyz, owner, 1)
    one = Track(9, False, t.frames[:1], t.boxes[:1] * [1, 1, 0, 0] + [0, 0, 1, 1], t.scores[:1], t.online[:1], None)
    rec = recover_tracks([one], cloud.xyz, cloud.origin, result.mapping, result.offsets, result.indices)
    assert rec.cylinders == [] and len(rec.failures) == 1 and rec.failures[0].reason


def test_fragments_of_one_pipe_are_fused_and_a_flange_cuts_a_run():
    rng = np.random.default_rng(2)
    pipe = cylinder_surface((1, 1, 0.1), (1, 1, 3.0), 0.05, 8000.0, rng)
    # a 4 cm flange at z = 2 as the synthesiser builds one: a rim of 1.6 radii and two annular faces
    rim = cylinder_surface((1, 1, 1.98), (1, 1, 2.02), 0.08, 40000.0, rng)
    rho, phi = np.sqrt(rng.uniform(0.05 ** 2, 0.08 ** 2, 600)), rng.uniform(0, 2 * np.pi, 600)
    faces = np.c_[1 + rho * np.cos(phi), 1 + rho * np.sin(phi), np.where(np.arange(600) % 2, 1.98, 2.02)]
    flange = np.concatenate([rim, faces])
    xyz = np.concatenate([pipe, flange]).astype(np.float32)
    owner = np.r_[np.ones(len(pipe), int), np.full(len(flange), 2)]
    cloud = PointCloud(xyz)
    result = slice_cloud(cloud, params=SliceParams())
    full = gt_track(result, xyz, owner, 1)
    # the run split into two tracks by a gap of two frames: fused back into one
    a = Track(1, False, full.frames[:8], full.boxes[:8], full.scores[:8], full.online[:8], None)
    b = Track(2, False, full.frames[10:17], full.boxes[10:17], full.scores[10:17], full.online[10:17], None)
    rec = recover_tracks([a, b], xyz, cloud.origin, result.mapping, result.offsets, result.indices,
                         params=RecoveryParams(split_at_flanges=False))
    assert len(rec.cylinders) == 1 and set(rec.cylinder_of_track) == {1, 2}
    # the flange at z = 2 is found, and the whole run is cut there into two cylinders
    fit = fit_cylinder(xyz[owner == 1].astype(float))
    brk = flange_breaks(fit, xyz.astype(float))
    assert len(brk) >= 1 and np.all(np.abs(fit.p0[2] + brk - 2.0) < 0.08)
    # a beam the pipe passes beside is not a flange
    from slicetrack.geometry.sampling import box_surface
    beam = box_surface((1.07, 0.8, 0.95), (1.25, 1.2, 1.05), 40000.0, rng)
    brk = flange_breaks(fit, np.concatenate([xyz.astype(float), beam]))
    assert np.all(np.abs(fit.p0[2] + brk - 2.0) < 0.08), brk
    rec = recover_tracks([full], xyz, cloud.origin, result.mapping, result.offsets, result.indices)
    ends = sorted((min(c.p0[2], c.p1[2]), max(c.p0[2], c.p1[2])) for c in rec.cylinders)
    assert len(ends) == 2 and ends[0][1] < 2.05 and ends[1][0] > 1.95, ends
    # and with cuts off, one cylinder over the whole run
    rec = recover_tracks([full], xyz, cloud.origin, result.mapping, result.offsets, result.indices,
                         params=RecoveryParams(split_at_flanges=False))
    assert len(rec.cylinders) == 1 and rec.cylinders[0].length > 2.5


def test_a_track_that_begins_at_a_flange_is_not_fused_across_it():
    """One track ends below a flange, the next begins in the slice that holds it: the flange is at
    the second run's end, too near it to cut, but the two are two truth cylinders all the same."""
    rng = np.random.default_rng(5)
    pipe = cylinder_surface((1, 1, 0.1), (1, 1, 3.0), 0.05, 8000.0, rng)
    rim = cylinder_surface((1, 1, 1.98), (1, 1, 2.02), 0.08, 40000.0, rng)
    rho, phi = np.sqrt(rng.uniform(0.05 ** 2, 0.08 ** 2, 600)), rng.uniform(0, 2 * np.pi, 600)
    faces = np.c_[1 + rho * np.cos(phi), 1 + rho * np.sin(phi), np.where(np.arange(600) % 2, 1.98, 2.02)]
    xyz = np.concatenate([pipe, rim, faces]).astype(np.float32)
    owner = np.r_[np.ones(len(pipe), int), np.full(len(rim) + len(faces), 2)]
    cloud = PointCloud(xyz)
    result = slice_cloud(cloud, params=SliceParams())
    full = gt_track(result, xyz, owner, 1)
    z = np.array([np.median(xyz[result.indices[result.offsets[f - 1]:result.offsets[f]], 2]) for f in full.frames])
    at = int(np.argmin(np.abs(z - 2.0)))                   # the slice holding the flange
    a = Track(1, False, full.frames[:at], full.boxes[:at], full.scores[:at], full.online[:at], None)
    b = Track(2, False, full.frames[at:], full.boxes[at:], full.scores[at:], full.online[at:], None)
    args = (xyz, cloud.origin, result.mapping, result.offsets, result.indices)
    rec = recover_tracks([a, b], *args)
    ends = sorted((min(c.p0[2], c.p1[2]), max(c.p0[2], c.p1[2])) for c in rec.cylinders)
    assert len(ends) == 2 and ends[0][1] < 2.05 and ends[1][0] > 1.9, ends
    # without the flange the two tracks are one pipe
    plain = np.arange(len(pipe))
    result = slice_cloud(PointCloud(xyz[plain]), params=SliceParams())
    full = gt_track(result, xyz[plain], owner[plain], 1)
    a = Track(1, False, full.frames[:at], full.boxes[:at], full.scores[:at], full.online[:at], None)
    b = Track(2, False, full.frames[at:], full.boxes[at:], full.scores[at:], full.online[at:], None)
    rec = recover_tracks([a, b], xyz[plain], cloud.origin, result.mapping, result.offsets, result.indices)
    assert len(rec.cylinders) == 1 and rec.cylinders[0].length > 2.5


def test_a_sphere_is_not_recovered_as_a_cylinder():
    from slicetrack.geometry.sampling import sphere_surface

    rng = np.random.default_rng(5)
    ball = sphere_surface((1.0, 1.0, 1.0), 0.3, 6000.0, rng)
    pipe = cylinder_surface((2.0, 1.0, 0.2), (2.0, 1.0, 1.8), 0.3, 3000.0, rng)   # same radius, for contrast
    xyz = np.concatenate([ball, pipe]).astype(np.float32)
    owner = np.r_[np.ones(len(ball), int), np.full(len(pipe), 2)]
    result = slice_cloud(PointCloud(xyz), params=SliceParams())
    tracks = [gt_track(result, xyz, owner, 1), gt_track(result, xyz, owner, 2)]
    rec = recover_tracks(tracks, xyz, np.zeros(3), result.mapping, result.offsets, result.indices)
    assert len(rec.cylinders) == 1 and rec.cylinder_of_track == {2: 1}
    assert len(rec.failures) == 1 and rec.failures[0].tracks[0][1] == 1
    assert "radius changes" in rec.failures[0].reason     # the taper rule, not the length floor


def test_a_support_beside_a_pipes_middle_is_no_taper_and_a_sphere_still_is():
    """A support beside a pipe's middle third, 0.3-0.5 radii off its surface, moves that third's
    median distance from the axis over the points within half a radius past the taper bar; within a
    quarter radius the support is out of it, and a sphere's band (0.15 radii off the cylinder that
    fits it) is still in."""
    from slicetrack.detection.cylinder_checks import radius_change
    from slicetrack.geometry.sampling import sphere_surface

    rng = np.random.default_rng(6)
    r = 0.3
    pipe = cylinder_surface((0.0, 0.0, 0.0), (3.0, 0.0, 0.0), r, 3000.0, rng)
    pipe += rng.normal(0, 0.03 * r, pipe.shape)
    n = len(pipe) // 3
    support = np.c_[rng.uniform(1.2, 1.8, n), rng.uniform(-0.15, 0.15, n), -r * rng.uniform(1.3, 1.5, n)]
    pts = np.concatenate([pipe, support])
    fit = fit_cylinder(pts, axis=(1, 0, 0))
    assert fit.ok and fit.radius == pytest.approx(r, rel=0.03)
    bar = RecoveryParams().max_radius_change * r + 0.002
    assert radius_change(fit, pts, band=0.5) > bar                     # the support moves the middle
    assert radius_change(fit, pts, band=RecoveryParams().radius_change_band) < 0.5 * bar
    ball = sphere_surface((0.0, 0.0, 0.0), r, 6000.0, rng)
    ball = ball[np.abs(ball[:, 0]) < 0.8 * r]                          # the band a cylinder fits best
    round_ = fit_cylinder(ball, axis=(1, 0, 0))
    assert round_.ok
    assert radius_change(round_, ball, band=RecoveryParams().radius_change_band) > 0.04 * round_.radius + 0.002


def test_fits_far_noisier_than_the_scene_are_refused():
    from slicetrack.detection.recovery import Recovered, reject_rms_outliers
    from slicetrack.geometry.cylinder_fit import CylinderFit

    def rec(k, r, rms):
        fit = CylinderFit(True, "", np.zeros(3), np.array([0, 0, 1.0]), r, np.ones(10, bool), rms, 10)
        return Recovered((("z", k),), fit, np.arange(10))

    pipes = [rec(k, r, 0.03 * r) for k, r in enumerate((0.03, 0.05, 0.1, 0.2, 0.5, 0.08), start=1)]
    edge = rec(7, 0.032, 0.0036)                       # a beam's edge: 0.11 radii, the scene 0.03
    kept, refused = reject_rms_outliers(pipes + [edge])
    assert [r.tracks for r in refused] == [edge.tracks] and "median" in refused[0].reason
    assert len(kept) == 6
    kept, refused = reject_rms_outliers(pipes[:3] + [edge])    # too few fits to know the scene's noise
    assert refused == [] and len(kept) == 4
    kept, refused = reject_rms_outliers(pipes + [edge], RecoveryParams(rms_outlier_factor=0))
    assert refused == []
    # a noise-free scan: a pipe whose band holds a tee's points stands, a circle through a rack does not
    clean = [rec(k, r, 0.004 * r) for k, r in enumerate((0.03, 0.05, 0.1, 0.2, 0.5, 0.08), start=1)]
    teed, rack = rec(7, 0.25, 0.02 * 0.25), rec(8, 0.225, 0.036 * 0.225)
    kept, refused = reject_rms_outliers(clean + [teed, rack])
    assert [r.tracks for r in refused] == [rack.tracks] and "floor of 0.03" in refused[0].reason
    kept, refused = reject_rms_outliers(clean + [teed, rack], RecoveryParams(rms_outlier_floor=0))
    assert [r.tracks for r in refused] == [teed.tracks, rack.tracks]


def test_a_circle_through_two_pipes_side_by_side_is_fitted_again_on_one():
    """A rack: two horizontal pipes 5 cm apart, their scanner-facing arcs in one variant track. The
    robust fit finds a circle through both arcs; the clusters across the axis take it back to one pipe."""
    rng = np.random.default_rng(3)
    scanner = np.array([0.0, -4.0, 0.5])
    pts = []
    for yc, r in ((1.0, 0.25), (1.5, 0.2)):
        p = cylinder_surface((0.0, yc, 1.5), (6.0, yc, 1.5), r, 3000.0, rng)
        normal = p - np.c_[p[:, 0], np.full(len(p), yc), np.full(len(p), 1.5)]
        seen = np.einsum("ij,ij->i", normal, scanner - p) > 0
        pts.append(p[seen] + rng.normal(0, 0.05 * r, (int(seen.sum()), 3)))    # 5 % noise
    xyz = np.concatenate(pts).astype(np.float32)
    result = slice_cloud(PointCloud(xyz), params=SliceParams())
    track = gt_track(result, xyz, np.ones(len(xyz), int), 1, variant=True)
    args = (xyz, np.zeros(3), result.mapping, result.offsets, result.indices)
    bridged = recover_tracks([track], *args, params=RecoveryParams(one_object=False, max_out_of_round=0)).cylinders
    assert len(bridged) == 1 and bridged[0].radius > 0.28          # neither pipe
    # ... and not round: without the refit, the roundness check refuses it
    alone = recover_tracks([track], *args, params=RecoveryParams(one_object=False))
    assert alone.cylinders == [] and "out of round" in alone.failures[0].reason
    (cyl,) = recover_tracks([track], *args).cylinders
    assert cyl.radius == pytest.approx(0.25, rel=0.05)
    mid = (np.asarray(cyl.p0) + np.asarray(cyl.p1)) / 2
    assert np.hypot(mid[1] - 1.0, mid[2] - 1.5) < 0.02
    assert angle_deg(np.asarray(cyl.p1) - np.asarray(cyl.p0), (1, 0, 0)) < 1.0


def test_one_vessel_seen_from_two_sides_is_not_split():
    """Two arcs of one circle (two scanners on opposite sides) are one object: their own circles overlap."""
    from slicetrack.detection.track_fit import _one_object

    rng = np.random.default_rng(8)
    r = 0.7
    ang = np.r_[rng.uniform(0.2, 1.6, 4000), rng.uniform(3.3, 4.7, 1500)]     # two 80-degree arcs
    x = rng.uniform(0, 5, len(ang))
    pts = np.c_[x, r * np.cos(ang), r * np.sin(ang)] + rng.normal(0, 0.01 * r, (len(ang), 3))
    fit = fit_cylinder(pts)
    assert fit.ok and fit.radius == pytest.approx(r, rel=0.05)
    assert _one_object(fit, pts, RecoveryParams()) is None
    # each arc's own circle is the vessel's: even when it may be as large as the fit's, the two
    # circles overlap, so they are one object
    assert _one_object(fit, pts, RecoveryParams(max_part_radius=10.0)) is None


@pytest.mark.parametrize("seed", [2, 3])
def test_a_flange_a_slab_caught_a_dozen_points_of_still_cuts_the_run(seed):
    """Slices hold points within 3.5 cm of their planes: a 4 cm flange leaves a dozen points on its
    ring, too few to cover 70 % of the sectors the pipe is seen in, as many as 14 random points reach."""
    rng = np.random.default_rng(seed)
    pipe = cylinder_surface((0, 0, 0.0), (0, 0, 2.0), 0.03, 1500.0, rng)
    a = rng.uniform(0, 2 * np.pi, 14)
    ring = np.c_[0.055 * np.cos(a), 0.055 * np.sin(a), rng.uniform(1.005, 1.045, 14)]
    pts = np.concatenate([pipe, ring])
    fit = fit_cylinder(pts)
    (brk,) = flange_breaks(fit, pts)
    assert (fit.p0 + brk * fit.axis)[2] == pytest.approx(1.025, abs=0.03)


def _tee(r, rb, noise, rng):
    """A pipe along z over 0-2 m with a tee at 1 m, built as the synthesiser builds one (the collar
    1.1 r + 5 mm over the branch's width plus 2 cm each side, and the branch's stub), and noise."""
    pipe = cylinder_surface((0, 0, 0.0), (0, 0, 2.0), r, 8000.0, rng)
    collar_r = 1.1 * r + 0.005
    collar = cylinder_surface((0, 0, 1 - rb - 0.02), (0, 0, 1 + rb + 0.02), collar_r, 40000.0, rng)
    stub = cylinder_surface((0, 0, 1.0), (collar_r + 0.03, 0, 1.0), 1.1 * rb + 0.004, 40000.0, rng)
    tee = np.concatenate([pipe, collar, stub])
    return pipe, tee + rng.normal(0, noise * r, tee.shape)


def _flange_ring(r, rng, *, noise=0.0, at=1.0):
    """The synthesiser's flange of a pipe of radius ``r`` at ``at`` along z: the rim r + max(2.5 cm,
    0.6 r) across and max(4 cm, r / 2) long, and its two faces."""
    r_f, half = r + max(0.025, 0.6 * r), max(0.04, 0.5 * r) / 2
    rim = cylinder_surface((0, 0, at - half), (0, 0, at + half), r_f, 40000.0, rng)
    rho, phi = np.sqrt(rng.uniform(r ** 2, r_f ** 2, 600)), rng.uniform(0, 2 * np.pi, 600)
    faces = np.c_[rho * np.cos(phi), rho * np.sin(phi), np.where(np.arange(600) % 2, at - half, at + half)]
    ring = np.concatenate([rim, faces])
    return ring + rng.normal(0, noise * r, ring.shape)


@pytest.mark.parametrize("r, rb", [(0.02, 0.02), (0.03, 0.02), (0.05, 0.025)])
def test_a_tees_collar_is_no_flange_and_a_flange_still_is(r, rb):
    """Medium plant 777 at 3 % noise: three pipes of 2-5 cm radius were cut at their tees (the
    collar, 0.1 r + 5 mm proud of the pipe, is a concentric ring at 1.25-1.35 radii), and each run
    was found as two cylinders, the shorter a false detection. Built as the synthesiser builds them:
    the collar over the branch's width plus 2 cm each side, and the branch's stub, at 3 % noise."""
    rng = np.random.default_rng(5)
    pipe, tee = _tee(r, rb, 0.03, rng)
    fit = fit_cylinder(pipe)
    assert len(flange_breaks(fit, tee)) == 0
    brk = flange_breaks(fit, np.concatenate([pipe, _flange_ring(r, rng)]))
    assert len(brk) >= 1 and np.all(np.abs(fit.p0[2] + brk * fit.axis[2] - 1.0) < 0.08), brk


def test_the_noise_of_a_dense_pipe_is_no_flange():
    """At 10 % noise the pipe's own surface reaches 1.25 radii, where flanges are looked for."""
    rng = np.random.default_rng(100)
    pts = cylinder_surface((0, 0, 0.0), (0, 0, 2.0), 0.05, 200000.0, rng)
    pts += rng.normal(0, 0.005, pts.shape)
    fit = fit_cylinder(pts)
    assert fit.ok and len(flange_breaks(fit, pts)) == 0


def test_pieces_of_a_long_pipe_far_apart_are_fused_and_a_parallel_pipe_is_not():
    """A 17 m rack pipe seen in two pieces 6 m apart is one cylinder; its neighbour 0.3 m away stays apart."""
    from slicetrack.detection.recovery import Recovered, fuse

    rng = np.random.default_rng(6)
    parts = [cylinder_surface((x0, 1.0, 3.0), (x1, 1.0, 3.0), 0.1, 3000.0, rng)
             for x0, x1 in ((0.3, 5.6), (11.9, 17.3))]
    parts.append(cylinder_surface((0.3, 1.3, 3.0), (17.3, 1.3, 3.0), 0.1, 3000.0, rng))
    xyz = np.concatenate(parts)
    items, start = [], 0
    for k, p in enumerate(parts, start=1):
        idx = np.arange(start, start + len(p))
        start += len(p)
        items.append(Recovered((("z", k),), fit_cylinder(p), idx))
    fused = fuse(items, xyz=xyz)
    assert sorted(len(r.tracks) for r in fused) == [1, 2]
    one = [r for r in fused if len(r.tracks) == 2][0]
    assert one.fit.length == pytest.approx(17.0, abs=0.1) and one.fit.radius == pytest.approx(0.1, rel=0.02)
    assert len(fuse(items, RecoveryParams(max_gap=1.5), xyz=xyz)) == 3


def test_fragments_whose_boxes_hold_mostly_clutter_are_fused_on_their_inliers():
    """Each fragment's fit kept its pipe and left out the clutter in its boxes; a fit on all their
    points together fails (under 30 % inliers), one on their inliers is the pipe."""
    from dataclasses import replace as dc_replace

    from slicetrack.detection.recovery import Recovered, fuse

    rng = np.random.default_rng(9)
    chunks, items, start = [], [], 0
    for k, (x0, x1) in enumerate(((1.2, 3.7), (7.5, 17.6)), start=1):
        pipe = cylinder_surface((x0, 1.0, 3.0), (x1, 1.0, 3.0), 0.05, 3000.0, rng)
        clutter = rng.uniform((x0, 0.5, 2.5), (x1, 1.5, 3.5), (4 * len(pipe), 3))
        fit = fit_cylinder(pipe)
        fit = dc_replace(fit, inliers=np.r_[fit.inliers, np.zeros(len(clutter), bool)])
        items.append(Recovered((("x", k),), fit, np.arange(start, start + len(pipe) + len(clutter))))
        chunks += [pipe, clutter]
        start += len(pipe) + len(clutter)
    (one,) = fuse(items, xyz=np.concatenate(chunks))
    assert len(one.tracks) == 2 and one.fit.length == pytest.approx(16.4, abs=0.1)
    assert one.fit.radius == pytest.approx(0.05, rel=0.02)


def _seen_from(pts, scanner, *, noise=0.0, rng=None):
    """The points of a vertical surface about the z axis that face ``scanner``, with range noise
    (along the ray, as a scanner's) of ``noise`` m."""
    n = pts.copy()
    n[:, 2] = 0
    out = pts[np.einsum("ij,ij->i", n, scanner - pts) > 0]
    if noise:
        ray = out - scanner
        out = out + ray / np.linalg.norm(ray, axis=1)[:, None] * rng.normal(0, noise, (len(out), 1))
    return out


def test_out_of_round_measures_the_shape_not_the_noise():
    from slicetrack.detection.cylinder_checks import out_of_round
    from slicetrack.geometry.sampling import box_surface

    rng = np.random.default_rng(1)
    scanner = np.array([-4.0, -3.0, 1.0])
    for r in (0.03, 0.25):                         # 10 % range noise
        pipe = _seen_from(cylinder_surface((0, 0, 0), (0, 0, 2.0), r, 20000.0, rng), scanner, noise=0.1 * r, rng=rng)
        fit = fit_cylinder(pipe)
        departure, noise = out_of_round(fit, pipe)
        assert departure < 0.01 * r and noise == pytest.approx(0.05 * r, rel=0.3)   # the band halves it
    box = box_surface((0, 0, 0), (0.8, 0.6, 0.7), 20000.0, rng)       # a pump's two faces the scanner sees
    box = box[(box[:, 0] < 1e-6) | (box[:, 1] < 1e-6)] + rng.normal(0, 0.02, (1, 3))
    fit = fit_cylinder(box)
    assert fit.ok
    departure, _ = out_of_round(fit, box)
    assert departure > 0.05 * fit.radius


def test_boxes_and_beams_fitted_as_cylinders_are_refused_and_noisy_pipes_are_not():
    """A pump's box as a 0.4 m cylinder and an I-beam column's flange and web as a 7 cm pipe are
    refused; pipes at 10 % noise are kept, one of them with a neighbouring pipe in the band of a
    few sparse sectors."""
    from slicetrack.detection.recovery import Recovered, reject_out_of_round
    from slicetrack.geometry.sampling import box_surface, rectangle

    rng = np.random.default_rng(4)
    scanner = np.array([-4.0, -3.0, 1.0])
    box = box_surface((0, 0, 0), (0.8, 0.6, 0.7), 20000.0, rng)
    box = box[(box[:, 0] < 1e-6) | (box[:, 1] < 1e-6)] + rng.normal(0, 0.02, (1, 3)) + [5.0, 0, 0]
    flange = rectangle((-0.1, -0.15, 0), (0.2, 0, 0), (0, 0, 3.0), 20000.0, rng)
    web = rectangle((0, -0.15, 0), (0, 0.15, 0), (0, 0, 3.0), 20000.0, rng)
    beam = np.concatenate([flange, web[web[:, 1] < -0.01]]) + rng.normal(0, 0.004, (1, 3)) + [0, 5.0, 0]
    thin = _seen_from(cylinder_surface((0, 0, 0), (0, 0, 2.0), 0.06, 20000.0, rng), scanner, noise=0.006, rng=rng)
    wide = _seen_from(cylinder_surface((0, 0, 0), (0, 0, 2.0), 0.25, 20000.0, rng), scanner, noise=0.025, rng=rng)
    neighbour = _seen_from(cylinder_surface((0, 0, 0), (0, 0, 2.0), 0.03, 4500.0, rng), scanner - [0, 0.095, 0],
                           noise=0.003, rng=rng) + [0, 0.095, 0]
    objects = {"box": box, "beam": beam, "thin": thin + [0, -5.0, 0], "wide": wide + [-5.0, 0, 0],
               "neighboured": np.concatenate([thin, neighbour]) + [5.0, 5.0, 0]}
    xyz = np.concatenate(list(objects.values()))
    start = np.cumsum([0] + [len(p) for p in objects.values()])
    recovered = []
    for k, (name, pts) in enumerate(objects.items()):
        fit = fit_cylinder(pts)
        assert fit.ok, name
        recovered.append(Recovered((("z", k + 1),), fit, np.arange(start[k], start[k + 1])))
    radius = {name: r.fit.radius for name, r in zip(objects, recovered)}
    assert radius["box"] > 0.3 and radius["beam"] < 0.1 and radius["neighboured"] == pytest.approx(0.06, rel=0.1)
    kept, refused = reject_out_of_round(recovered, xyz)
    assert [r.tracks[0][1] for r in refused] == [1, 2] and all("out of round" in r.reason for r in refused)
    assert [r.tracks[0][1] for r in kept] == [3, 4, 5]
    # the neighbour holds a tenth of the points: over all sectors, not only the arc's core, the
    # pipe would have been refused too
    from slicetrack.detection.cylinder_checks import out_of_round

    fit = recovered[4].fit
    departure, noise = out_of_round(fit, objects["neighboured"], core=1.0)
    assert departure > 0.025 * fit.radius + 0.15 * noise
    kept, refused = reject_out_of_round(recovered, xyz, RecoveryParams(max_out_of_round=0))
    assert refused == [] and len(kept) == 5


def _slab_points(pts, interval=0.1, half_width=0.035):
    """The points z slices keep: within ``half_width`` of a plane every ``interval``."""
    off = np.abs((pts[:, 2] + interval / 2) % interval - interval / 2)
    return pts[off < half_width]


def test_a_tilted_pipe_seen_all_round_cuts_at_a_flange_seen_on_one_side():
    """A 45-degree pipe in z slices (medium plant 12's pipes 34 and 35): the stations see the pipe
    all round over the slices near its flange, but the slabs and the scanners' lines of sight leave
    only one side of the flange's thin disc, tightly at one distance from the axis."""
    rng = np.random.default_rng(11)
    axis = np.array([0.0, 1.0, 1.0]) / np.sqrt(2)
    a, b = np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.5, 1.5])
    pipe = cylinder_surface(a, b, 0.05, 30000.0, rng)
    centre = a + axis * (0.7 / axis[2])                              # in a slab's middle
    rim = cylinder_surface(centre - 0.02 * axis, centre + 0.02 * axis, 0.08, 400000.0, rng)
    side = np.cross(axis, [1.0, 0.0, 0.0])
    q = rim - centre
    q -= (q @ axis)[:, None] * axis
    rim = rim[(q @ side) / np.linalg.norm(q, axis=1) > np.cos(np.radians(65))]   # a 130-degree arc
    pts = _slab_points(np.concatenate([pipe, rim]))
    pts += rng.normal(0, 0.0005, pts.shape)
    fit = fit_cylinder(_slab_points(pipe))
    brk = flange_breaks(fit, pts)
    assert 1 <= len(brk) <= 2, brk                                   # the 4 cm disc may straddle two bins
    assert all(np.linalg.norm(fit.p0 + t * fit.axis - centre) < 0.05 for t in brk), brk
    # the ring in that slab covers one side only: fewer sectors than the pipe is seen in nearby
    from slicetrack.detection.cylinder_checks import axial_radial
    t, rho, ang = axial_radial(pts, fit)
    ring = (rho > 1.25 * fit.radius) & (np.abs(t - brk[0]) < 0.05)
    sectors = np.unique(np.floor((ang[ring] + np.pi) / (2 * np.pi) * 12).astype(int) % 12)
    assert 4 <= len(sectors) <= 8, sectors
    # a flat face as wide (rho = d / cos) in the same sectors is no flange
    d = 0.08
    face_ang = rng.uniform(ang[ring].min(), ang[ring].max(), 300)
    mid = float(np.median(ang[ring]))
    r_face = d / np.cos(face_ang - mid)
    tt = brk[0] + rng.uniform(-0.02, 0.02, 300)
    # axial_radial measures angles from its own frame: rebuild the points from (t, rho, angle)
    # about the first ring point (mirrored or not, rho = d / cos(angle - mid) is a straight face)
    t0, r0, a0 = axial_radial(pts[ring][:1], fit)
    q = pts[ring][0] - fit.p0 - t0[0] * fit.axis
    u = q / np.linalg.norm(q)
    w = np.cross(fit.axis, u)
    face = fit.p0 + tt[:, None] * fit.axis + (r_face * np.cos(face_ang - a0[0]))[:, None] * u \
        + (r_face * np.sin(face_ang - a0[0]))[:, None] * w
    flat = np.concatenate([pts[~ring], face])
    assert len(flange_breaks(fit, flat)) == 0


def _pipe_with_flange(rim_density: float, *, faces: bool = False, seed: int = 5):
    """A vertical pipe (r 0.05 m, z 0.1-3.0) with a flange's rim at z = 2 (and its two annular
    faces), sliced along z: the points, cloud, slicing, the pipe's perfect track and the median z
    of each of its frames."""
    rng = np.random.default_rng(seed)
    pipe = cylinder_surface((1, 1, 0.1), (1, 1, 3.0), 0.05, 8000.0, rng)
    parts = [cylinder_surface((1, 1, 1.98), (1, 1, 2.02), 0.08, rim_density, rng)]
    if faces:
        rho, phi = np.sqrt(rng.uniform(0.05 ** 2, 0.08 ** 2, 600)), rng.uniform(0, 2 * np.pi, 600)
        parts.append(np.c_[1 + rho * np.cos(phi), 1 + rho * np.sin(phi), np.where(np.arange(600) % 2, 1.98, 2.02)])
    flange = np.concatenate(parts)
    xyz = np.concatenate([pipe, flange]).astype(np.float32)
    owner = np.r_[np.ones(len(pipe), int), np.full(len(flange), 2)]
    cloud = PointCloud(xyz)
    result = slice_cloud(cloud, params=SliceParams())
    full = gt_track(result, xyz, owner, 1)
    z = np.array([np.median(xyz[result.indices[result.offsets[f - 1]:result.offsets[f]], 2]) for f in full.frames])
    return xyz, cloud, result, full, z


def test_a_flange_just_short_of_a_runs_end_cuts_off_the_next_pipes_stub():
    """A track that ran one slice past a flange into the next pipe: the cylinder ends at the flange
    (the stub beyond it is the next pipe's, too short to stand alone), so it is not fused across
    with the track of that pipe."""
    xyz, cloud, result, full, z = _pipe_with_flange(40000.0)
    past = int(np.flatnonzero(z > 2.1)[0]) + 1                # the slices up to one past the flange
    a = Track(1, False, full.frames[:past], full.boxes[:past], full.scores[:past], full.online[:past], None)
    rest = int(np.flatnonzero(z > 2.2)[0])
    b = Track(2, False, full.frames[rest:], full.boxes[rest:], full.scores[rest:], full.online[rest:], None)
    rec = recover_tracks([a, b], xyz, cloud.origin, result.mapping, result.offsets, result.indices)
    ends = sorted((min(c.p0[2], c.p1[2]), max(c.p0[2], c.p1[2])) for c in rec.cylinders)
    assert len(ends) == 2 and ends[0][1] < 2.02 and ends[1][0] > 2.0, ends


def test_end_frames_whose_points_miss_the_fit_are_left_out():
    from slicetrack.detection.track_fit import end_frames_off

    frames = np.arange(10, 20)
    pf = np.repeat(frames, 10)
    inl = np.ones(100, bool)
    assert end_frames_off(frames, pf, inl, 0.3) == (0, 0)
    inl[:10] = False                       # frame 10: none inliers
    inl[10:18] = False                     # frame 11: 2 of 10
    inl[95:] = False                       # frame 19: half: kept
    assert end_frames_off(frames, pf, inl, 0.3) == (2, 0)
    inl[90:] = False                       # frame 19 none
    assert end_frames_off(frames, pf, inl, 0.3) == (2, 1)
    # a frame with too few points to judge is passed over, and dropped with the bad one beyond it
    few = pf != 12
    few[np.flatnonzero(pf == 12)[:2]] = True
    assert end_frames_off(frames, pf[few], inl[few], 0.3) == (2, 1)
    # no frame agrees: nothing to cut; at least three judged frames stay
    assert end_frames_off(frames, pf, np.zeros(100, bool), 0.3) == (0, 0)
    bad_all_but_two = np.zeros(100, bool)
    bad_all_but_two[40:60] = True
    assert sum(end_frames_off(frames, pf, bad_all_but_two, 0.3)) <= 7


def test_a_track_born_on_another_object_is_fitted_without_its_first_frames():
    """A track that began on a box beside the pipe and was bridged to it: its first frames hold
    the box's points, which are left out, and the fit is the pipe's."""
    from slicetrack.geometry.sampling import box_surface

    rng = np.random.default_rng(12)
    pipe = cylinder_surface((1, 1, 1.0), (1, 1, 2.5), 0.1, 6000.0, rng)
    block = box_surface((1.05, 0.85, 0.75), (1.3, 1.15, 0.98), 6000.0, rng)    # two slices below it
    xyz = np.concatenate([pipe, block]).astype(np.float32)
    owner = np.r_[np.ones(len(pipe), int), np.full(len(block), 2)]
    cloud = PointCloud(xyz)
    result = slice_cloud(cloud, params=SliceParams())
    p = gt_track(result, xyz, owner, 1)
    q = gt_track(result, xyz, owner, 2)
    lead = q.frames < p.frames[0]
    frames = np.r_[q.frames[lead], p.frames]
    boxes = np.r_[q.boxes[lead], p.boxes]
    n = len(frames)
    track = Track(1, False, frames, boxes, np.full(n, 0.9), np.ones(n, bool), None)
    args = (xyz, cloud.origin, result.mapping, result.offsets, result.indices)
    rec = recover_tracks([track], *args)
    assert len(rec.cylinders) == 1, rec.failures
    c = rec.cylinders[0]
    assert min(c.p0[2], c.p1[2]) > 0.95 and c.radius == pytest.approx(0.1, rel=0.05)
    off = recover_tracks([track], *args, params=RecoveryParams(min_end_share=0))
    assert len(off.cylinders) == 1 and min(off.cylinders[0].p0[2], off.cylinders[0].p1[2]) < 0.95


def test_a_flange_in_the_frames_a_trim_leaves_out_still_ends_the_cylinder(monkeypatch):
    """The track of the pipe above a dense flange begins in the flange's slice, where few of its
    points are the pipe's: that frame is left out of the fit, but the flange found on the whole run
    stays with it, so the pipe below is not fused across it."""
    import slicetrack.detection.track_fit as track_fit

    xyz, cloud, result, full, z = _pipe_with_flange(400000.0)
    at = int(np.argmin(np.abs(z - 2.0)))                   # the slice holding the flange
    a = Track(1, False, full.frames[:at - 1], full.boxes[:at - 1], full.scores[:at - 1], full.online[:at - 1], None)
    b = Track(2, False, full.frames[at:], full.boxes[at:], full.scores[at:], full.online[at:], None)
    args = (xyz, cloud.origin, result.mapping, result.offsets, result.indices)
    trims = []
    original = track_fit.end_frames_off
    monkeypatch.setattr(track_fit, "end_frames_off", lambda *p, **k: trims.append(original(*p, **k)) or trims[-1])
    rec = recover_tracks([a, b], *args)
    assert (1, 0) in trims                                  # b's flange slice was left out
    ends = sorted((min(c.p0[2], c.p1[2]), max(c.p0[2], c.p1[2])) for c in rec.cylinders)
    assert len(ends) == 2 and ends[0][1] < 2.0 and ends[1][0] > 2.0, ends
    # without the flanges found before the trim, nothing stops the fusion
    split = track_fit._split
    monkeypatch.setattr(track_fit, "_split", lambda *p, known=None, **k: split(*p, **k))
    assert len(recover_tracks([a, b], *args).cylinders) == 1


def test_a_fit_on_fewer_inliers_than_a_track_needs_is_a_failure():
    """A box of clutter holding a few points of a thin pipe: the fit finds a circle on a handful of
    points (at 5 % noise medium plant 12 kept such a 0.4 m piece on 13 inliers of 39 points)."""
    rng = np.random.default_rng(7)
    pipe = cylinder_surface((1, 1, 0.2), (1, 1, 0.8), 0.03, 200.0, rng)
    clutter = rng.uniform((0.9, 0.9, 0.2), (1.1, 1.1, 0.8), (60, 3))
    xyz = np.concatenate([pipe, clutter]).astype(np.float32)
    result = slice_cloud(PointCloud(xyz), params=SliceParams())
    track = gt_track(result, xyz, np.ones(len(xyz), int), 1)
    rec = recover_tracks([track], xyz, np.zeros(3), result.mapping, result.offsets, result.indices)
    assert rec.cylinders == [] and len(rec.failures) == 1
    reason = rec.failures[0].reason
    assert "inliers (fewer than 30)" in reason and 10 <= int(reason.split()[0]) < 30, reason
    # the same fit stands when fewer inliers are enough: the inlier count refused it (the taper
    # check is off here: what is left of a fit on clutter tapers with SciPy 1.17 and NumPy 2.4, a
    # 0.066 m fit refused as a cone, where it did not with older versions)
    loose = recover_tracks([track], xyz, np.zeros(3), result.mapping, result.offsets, result.indices,
                           params=RecoveryParams(min_points=10, max_radius_change=10.0))
    assert len(loose.cylinders) == 1 and 10 <= loose.cylinders[0].n_points < 30


def test_a_fit_a_plane_explains_as_well_is_flat_whatever_its_arc():
    """At 5 % noise a 1.07 m circle through the arcs of two rack pipes, its axis 10 degrees off
    theirs, covered 220 degrees of arc while a plane fitted its inliers as well as it did; the arc
    rule alone let it through."""
    from slicetrack.detection.cylinder_checks import arc_and_flatness
    from slicetrack.detection.recovery import shape_failure
    from slicetrack.geometry.cylinder_fit import CylinderFit

    rng = np.random.default_rng(8)
    plate = np.c_[rng.uniform(-1, 1, 4000), rng.uniform(-0.4, 0.4, 4000), rng.normal(0, 0.01, 4000)]
    # an axis crossing the plate, steeply: its points lie all round it
    p0, p1 = np.array([-0.3, 0, -1.0]), np.array([0.3, 0, 1.0])
    fit = CylinderFit(True, "", p0, p1, 0.5, np.ones(len(plate), bool), 0.012, len(plate))
    arc, flat = arc_and_flatness(fit, plate)
    assert arc >= RecoveryParams().min_arc_deg and flat < 2.0
    assert "flat" in shape_failure(fit, plate)
    assert shape_failure(fit, plate, RecoveryParams(max_flat_any_arc=0.0)) == ""   # the arc rule passes it
    # a pipe's own fit stands: a plane is far worse on its arc
    pipe = cylinder_surface((0, 0, 0), (0, 0, 2), 0.1, 3000.0, rng)
    pipe += rng.normal(0, 0.005, pipe.shape)
    own = fit_cylinder(pipe)
    assert own.ok and shape_failure(own, pipe) == ""


def test_a_narrow_arc_stands_when_round_and_not_when_its_circle_misses_the_points():
    """A horizontal pipe in z slices is seen from one side: an arc of 80-140 degrees, which at 3 %
    noise a plane fits only 3-4 times worse than the cylinder (medium plant 777's pipes of 0.2 and
    0.3 m: 3.1 and 5.1). It stands when its surface is round with a margin; a circle whose sectors
    miss the points does not."""
    from slicetrack.detection.recovery import shape_failure
    from slicetrack.geometry.cylinder_fit import CylinderFit

    rng = np.random.default_rng(0)
    r = 0.3
    phi = rng.uniform(np.radians(40), np.radians(140), 8000)              # from above
    pts = np.c_[rng.uniform(0, 3.0, 8000), r * np.cos(phi), r * np.sin(phi)] + rng.normal(0, 0.03 * r, (8000, 3))
    fit = fit_cylinder(pts, axis=(1, 0, 0))
    assert fit.ok and fit.radius == pytest.approx(r, rel=0.03)
    assert shape_failure(fit, pts) == ""
    assert "flat" in shape_failure(fit, pts, RecoveryParams(narrow_arc_round=0))   # the arc rule alone
    # a circle 20 % too wide through the arc's crest: as close to the points on average, not round
    wide = 1.2 * r
    p0, p1 = np.array([0.0, 0.0, r - wide]), np.array([3.0, 0.0, r - wide])
    t = np.hypot(pts[:, 1], pts[:, 2] - (r - wide))
    inl = np.abs(t - wide) < 0.15 * wide
    bad = CylinderFit(True, "", p0, p1, wide, inl, fit.rms, int(inl.sum()))
    assert "flat" in shape_failure(bad, pts)
    assert shape_failure(bad, pts, RecoveryParams(narrow_arc_round=100.0)) == ""   # refused for its roundness


def test_a_horizontal_tank_seen_from_one_side_in_z_slices_is_recovered():
    """Medium plant 777 at 3 % noise: a horizontal tank (r 0.9 m) seen from one side in 14 z
    slices, as one variant track of strips 0.25 m across at most, was started at the radius of
    those strips and fitted at r 0.57 m, then refused as flat. Started from the circle its points
    make seen along the strips, judged round on its narrow arc and sized against the frames it was
    seen in, it is found."""
    rng = np.random.default_rng(7)
    r = 0.9
    p = cylinder_surface((0.0, 1.0, 1.5), (0.0, 3.0, 1.5), r, 8000.0, rng)
    up = np.degrees(np.arctan2(p[:, 2] - 1.5, -p[:, 0]))                  # 0 towards the scanner at -x
    p = p[(up > -30) & (up < 60)]
    xyz = (p + rng.normal(0, 0.03 * r, p.shape)).astype(np.float32)
    result = slice_cloud(PointCloud(xyz), params=SliceParams())
    track = gt_track(result, xyz, np.ones(len(xyz), int), 1, variant=True)
    assert track.boxes[:, 2:].min(axis=1).max() * result.mapping.pixel < 0.4     # strips, none near 2r across
    args = (xyz, np.zeros(3), result.mapping, result.offsets, result.indices)
    (c,) = recover_tracks([track], *args).cylinders
    assert c.radius == pytest.approx(r, rel=0.05) and angle_deg(c.p1 - c.p0, (0, 1, 0)) < 1.0
    mid = (np.asarray(c.p0) + np.asarray(c.p1)) / 2
    assert np.hypot(mid[0], mid[2] - 1.5) < 0.05
    # each of the three changes is needed here (the circle start when the gaps' points are not read)
    (old_start,) = recover_tracks([track], *args, params=RecoveryParams(variant_circle_start=False,
                                                                         refit_across_gaps=0)).cylinders
    assert abs(old_start.radius - r) > 0.05 * r
    (gaps,) = recover_tracks([track], *args, params=RecoveryParams(variant_circle_start=False)).cylinders
    assert gaps.radius == pytest.approx(r, rel=0.05)         # the gaps' points take the fit to the tank
    flat = recover_tracks([track], *args, params=RecoveryParams(narrow_arc_round=0))
    assert flat.cylinders == [] and "flat" in flat.failures[0].reason
    boxed = recover_tracks([track], *args, params=RecoveryParams(variant_span=False))
    assert boxed.cylinders == [] and "wider than its boxes" in boxed.failures[0].reason
    # the frames count only where the tracker saw the strip: bridged frames are guesses
    seen = replace(track, online=np.arange(len(track.frames)) % 3 == 0)
    assert recover_tracks([seen], *args).cylinders == []


def _pipe_along_y(rng, r: float, *, y: tuple[float, float], density: float, arc: tuple[float, float],
                  noise: float, extra: list | None = None, zc: float = 1.55):
    """A horizontal pipe of radius ``r`` along y at ``x = 0, z = zc`` (with ``extra`` points of its
    own: a flange), seen over ``arc`` degrees around it (0 towards -x, up positive) with Gaussian
    noise of ``noise`` radii, above a floor at z = 1 that fixes the z slabs' phase, sliced along z.
    Returns ``(xyz, slicing result, the pipe's track)``."""
    p = np.vstack([cylinder_surface((0.0, y[0], zc), (0.0, y[1], zc), r, density, rng)] + (extra or []))
    up = np.degrees(np.arctan2(p[:, 2] - zc, -p[:, 0]))
    p = p[(up > arc[0]) & (up < arc[1])]
    p = p + rng.normal(0, noise * r, p.shape)
    floor = np.c_[rng.uniform(-1, 1, 4000), rng.uniform(0, y[1] + 1.0, 4000), np.full(4000, 1.0)]
    xyz = np.concatenate([p, floor]).astype(np.float32)
    result = slice_cloud(PointCloud(xyz), params=SliceParams())
    owner = np.r_[np.ones(len(p), int), np.zeros(len(floor), int)]
    return xyz, result, gt_track(result, xyz, owner, 1, variant=True)


def _pipe_across_slabs(seed: int):
    """A horizontal 0.1 m pipe along y, seen from below one side (an arc of 120 degrees) at 10 %
    noise, centred in a z slab so that the slabs hold its middle band and graze its top and bottom.
    Returns ``(xyz, slicing result, track)``."""
    return _pipe_along_y(np.random.default_rng(seed), 0.1, y=(1.0, 4.0), density=600.0, arc=(-90, 30), noise=0.1)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_pipe_the_slabs_cut_along_is_fitted_with_the_points_between_them(seed):
    """``refit_across_gaps``: the slabs hold three bands of a horizontal pipe's arc, through which a
    narrower circle passes nearly as well (fitted 17-30 % narrow, no match, or refused as out of
    round); with the points between the slabs in the track's boxes the radius comes within 5 %."""
    xyz, result, track = _pipe_across_slabs(seed)
    args = (xyz, np.zeros(3), result.mapping, result.offsets, result.indices)
    slabs = recover_tracks([track], *args, params=RecoveryParams(refit_across_gaps=0)).cylinders
    assert not any(abs(c.radius - 0.1) <= 0.015 for c in slabs)
    (c,) = recover_tracks([track], *args).cylinders
    assert c.radius == pytest.approx(0.1, rel=0.05)
    assert angle_deg(np.asarray(c.p1) - np.asarray(c.p0), (0, 1, 0)) < 1.0
    mid = (np.asarray(c.p0) + np.asarray(c.p1)) / 2
    assert np.hypot(mid[0], mid[2] - 1.55) < 0.02
    # kept only when it holds the old fit's inliers: none holds every one of them
    strict = recover_tracks([track], *args, params=RecoveryParams(refit_keep_inliers=1.0)).cylinders
    assert [x.radius for x in strict] == [x.radius for x in slabs]


def test_the_edge_of_a_tees_branch_is_no_flange():
    """Medium plant 12 at 0 % noise: the run of pipe 103 (r 0.25 m) that begins at a tee. z slabs
    cut the tee's downward branch into rings at one distance from the pipe's axis, tight in four
    sectors at the branch's edge; the pipe was cut there (twice: at both edges), and its two halves
    were never fused. The branch's side goes on along the pipe where a flange's ring ends."""
    from pathlib import Path

    from slicetrack.geometry.cylinder_fit import CylinderFit

    d = np.load(Path(__file__).parent / "data" / "tee_edge_medium12.npz")
    pts = d["points"].astype(np.float64)                  # the cloud around the run, from its p0
    fit = CylinderFit(True, "", np.zeros(3), d["axis"] * float(d["length"]), float(d["radius"]),
                      np.ones(len(pts), bool), 0.005, len(pts))
    assert len(flange_breaks(fit, pts)) == 0
    # the same ring, alone (the branch's side cut away beyond it), is a flange seen on one side
    t = (pts - fit.p0) @ fit.axis
    rho = np.linalg.norm(pts - np.outer(t, fit.axis), axis=1)
    lone = pts[~((rho > 1.25 * fit.radius) & (t < -0.1))]
    assert np.allclose(flange_breaks(fit, lone), [-0.025])


def test_no_fusion_reaches_across_a_flange_through_a_third_piece():
    """Medium plant 12 at 3 % noise: the run below a flange reached 9 cm past it (too near its end
    to cut), a short piece of the pipe above lay half a metre on, clear of the flange, and once
    those two were fused, the long run above overlapped the result and joined it as "the same pipe
    found twice": pipes 47 and 68 came out fused with the pipes below them."""
    from slicetrack.detection.recovery import Recovered, fuse

    rng = np.random.default_rng(6)
    xyz = cylinder_surface((1, 1, 3.9), (1, 1, 7.6), 0.05, 8000.0, rng)
    xyz += rng.normal(0, 0.0015, xyz.shape)
    flange = np.array([[1.0, 1.0, 6.07]])

    def piece(k, lo, hi, breaks):
        idx = np.flatnonzero((xyz[:, 2] >= lo) & (xyz[:, 2] <= hi))
        fit = fit_cylinder(xyz[idx])
        assert fit.ok
        return Recovered((("z", k),), fit, idx, breaks=breaks)

    below = piece(1, 3.9, 6.16, flange)
    short = piece(2, 6.7, 7.16, np.zeros((0, 3)))
    above = piece(3, 6.13, 7.56, flange)
    out = fuse([below, short, above], xyz=xyz)
    spans = sorted((round(min(r.fit.p0[2], r.fit.p1[2]), 1), round(max(r.fit.p0[2], r.fit.p1[2]), 1)) for r in out)
    assert spans == [(3.9, 6.2), (6.1, 7.6)], spans
    assert sorted(len(r.tracks) for r in out) == [1, 2]
    # with no flange found, the three are one pipe
    plain = [replace(r, breaks=np.zeros((0, 3))) for r in (below, short, above)]
    assert len(fuse(plain, xyz=xyz)) == 1


def test_a_fit_across_a_flange_another_fit_found_is_cut_there():
    """Two tracks follow one pipe over a flange and only one finds it: the other is cut there too
    (at 0 % noise medium plant 12's track 37 spanned the flange at x = 15.44 m that track 40 found,
    and came out as a false 12 m cylinder across it)."""
    from slicetrack.detection.recovery import Recovered, cut_at_shared_flanges, fuse

    rng = np.random.default_rng(9)
    xyz = cylinder_surface((1, 1, 3.9), (1, 1, 7.6), 0.05, 8000.0, rng)
    flange = np.array([[1.0, 1.0, 6.07]])

    def piece(k, lo, hi, breaks):
        idx = np.flatnonzero((xyz[:, 2] >= lo) & (xyz[:, 2] <= hi))
        return Recovered((("z", k),), fit_cylinder(xyz[idx]), idx, breaks=breaks)

    across, lower, upper = piece(1, 3.9, 7.6, np.zeros((0, 3))), piece(2, 3.9, 6.05, flange), piece(3, 6.1, 7.6, flange)
    cut = cut_at_shared_flanges([across, lower, upper], xyz)
    spans = sorted((round(min(r.fit.p0[2], r.fit.p1[2]), 1), round(max(r.fit.p0[2], r.fit.p1[2]), 1)) for r in cut)
    assert spans == [(3.9, 6.0), (3.9, 6.0), (6.1, 7.6), (6.1, 7.6)], spans
    assert all(len(r.breaks) == 1 for r in cut)
    out = fuse([across, lower, upper], xyz=xyz)
    assert sorted(sorted(k for _, k in r.tracks) for r in out) == [[1, 2], [1, 3]]
    # a parallel pipe's flange beside it is not its own; nor is one at its very end
    beside = replace(lower, breaks=flange + [0.3, 0, 0])
    assert len(cut_at_shared_flanges([across, beside], xyz)) == 2
    at_end = replace(lower, breaks=np.array([[1.0, 1.0, 7.55]]))
    assert len(cut_at_shared_flanges([across, at_end], xyz)) == 2
    # a short fit across it whose pieces are too short to stand goes: the others hold both pipes
    stub = piece(4, 5.85, 6.3, np.zeros((0, 3)))
    assert stub.fit.ok and stub.fit.length > RecoveryParams().min_length
    dropped = []
    kept = cut_at_shared_flanges([stub, lower, upper], xyz, failures=dropped)
    assert [r.tracks for r in kept] == [lower.tracks, upper.tracks]
    assert [r.tracks for r in dropped] == [stub.tracks] and "stubs" in dropped[0].reason   # said, in run.json


def test_a_short_piece_is_fused_on_the_longer_runs_line():
    """At 10 % noise a 0.46 m piece continuing a 2 m run was fitted 2.7 degrees off it: its own line
    put the run's far end 0.11 m away, and the two were left apart (one of them a false detection)."""
    from slicetrack.detection.recovery import Recovered, fuse
    from slicetrack.geometry.cylinder_fit import CylinderFit

    rng = np.random.default_rng(10)
    xyz = cylinder_surface((1, 1, 8.84), (1, 1, 11.2), 0.08, 6000.0, rng)
    xyz += rng.normal(0, 0.008, xyz.shape)
    run = np.flatnonzero(xyz[:, 2] <= 10.81)
    piece = np.flatnonzero(xyz[:, 2] >= 10.75)
    long_fit = fit_cylinder(xyz[run])
    tilt = np.radians(2.7)
    p0 = np.array([1.0, 1.0, 10.75])
    p1 = p0 + 0.46 * np.array([np.sin(tilt), 0, np.cos(tilt)])
    short_fit = CylinderFit(True, "", p0, p1, 0.082, np.ones(len(piece), bool), 0.004, len(piece))
    a = Recovered((("z", 1),), long_fit, run)
    b = Recovered((("z", 2),), short_fit, piece)
    out = fuse([a, b], xyz=xyz)
    assert len(out) == 1 and sorted(k for _, k in out[0].tracks) == [1, 2]
    assert out[0].fit.length > 2.2
    # a parallel pipe beside it is still another pipe
    beside = replace(b, fit=replace(short_fit, p0=p0 + [0.2, 0, 0], p1=p1 + [0.2, 0, 0]))
    assert len(fuse([a, beside], xyz=xyz)) == 2


def test_a_short_run_across_a_flange_is_two_stubs_not_a_cylinder():
    """A 0.6 m track across a flange: neither side is long enough to stand, so there is no cylinder
    (at 1 % noise medium plant 12 kept such a run whole, a false detection beside the two pipes)."""
    xyz, _, result, full, z = _pipe_with_flange(40000.0, faces=True, seed=11)
    near = np.flatnonzero(np.abs(z - 2.0) < 0.27)
    short = Track(1, False, full.frames[near], full.boxes[near], full.scores[near], full.online[near], None)
    args = (xyz, np.zeros(3), result.mapping, result.offsets, result.indices)
    # the flange's faces taper so short a run, and the pipe goes on beyond the track: those rules aside
    rp = RecoveryParams(max_radius_change=1.0, extend_share=0.0)
    rec = recover_tracks([short], *args, params=rp)
    assert rec.cylinders == [] and len(rec.failures) == 1 and "stubs of two pipes" in rec.failures[0].reason
    # without cuts at flanges it is one (wrong) cylinder across the flange
    rec = recover_tracks([short], *args, params=replace(rp, split_at_flanges=False))
    assert len(rec.cylinders) == 1


def test_a_run_the_tracker_lost_is_followed_to_its_pipes_ends_and_stops_at_a_flange():
    rng = np.random.default_rng(12)
    pipe = cylinder_surface((1, 1, 0.2), (1, 1, 2.8), 0.06, 8000.0, rng)
    pipe += rng.normal(0, 0.0006, pipe.shape)
    rim = cylinder_surface((1, 1, 1.98), (1, 1, 2.02), 0.096, 40000.0, rng)
    rho, phi = np.sqrt(rng.uniform(0.06 ** 2, 0.096 ** 2, 600)), rng.uniform(0, 2 * np.pi, 600)
    faces = np.c_[1 + rho * np.cos(phi), 1 + rho * np.sin(phi), np.where(np.arange(600) % 2, 1.98, 2.02)]

    def run(xyz, owner, params=None):
        result = slice_cloud(PointCloud(xyz), params=SliceParams())
        full = gt_track(result, xyz, owner, 1)
        z = np.array([np.median(xyz[result.indices[result.offsets[f - 1]:result.offsets[f]], 2]) for f in full.frames])
        keep = np.flatnonzero((z > 1.0) & (z < 1.6))                 # the frames the tracker held
        part = Track(1, False, full.frames[keep], full.boxes[keep], full.scores[keep], full.online[keep], None)
        args = (xyz, np.zeros(3), result.mapping, result.offsets, result.indices)
        ends = lambda rec: sorted((min(c.p0[2], c.p1[2]), max(c.p0[2], c.p1[2])) for c in rec.cylinders)  # noqa: E731
        # a track a person ended by hand is not followed past their frames
        by_hand = recover_boxes(part.frames, part.boxes, xyz, result.mapping, result.offsets, result.indices,
                                orientation="invariant")
        assert [max(r.fit.p0[2], r.fit.p1[2]) < 1.7 for r in by_hand if r.ok] == [True]
        return (ends(recover_tracks([part], *args, params=params)),
                ends(recover_tracks([part], *args, params=RecoveryParams(extend_share=0))))

    plain = pipe.astype(np.float32)
    grown, held = run(plain, np.ones(len(plain), int))
    assert len(grown) == 1 and grown[0][0] < 0.3 and grown[0][1] > 2.7, grown
    assert len(held) == 1 and held[0][0] > 0.9 and held[0][1] < 1.7, held
    # hidden for 0.3 m behind something, and seen at half its density beyond: followed across
    z = pipe[:, 2]
    seen = ((z < 1.9) | (z > 2.2)) & ((z < 2.2) | (np.arange(len(pipe)) % 2 == 0))
    grown, _ = run(pipe[seen].astype(np.float32), np.ones(int(seen.sum()), int))
    assert len(grown) == 1 and grown[0][0] < 0.3 and grown[0][1] > 2.7, grown
    # hidden for 0.6 m (six slices), and seen at a third of its density beyond (the small plant of
    # seed 21: a 4 cm pipe hidden for 0.5 m): followed across, but not when 5 frames without end it
    seen = ((z < 1.75) | (z > 2.35)) & ((z < 2.35) | (np.arange(len(pipe)) % 3 == 0))
    xyz, owner = pipe[seen].astype(np.float32), np.ones(int(seen.sum()), int)
    grown, _ = run(xyz, owner)
    assert len(grown) == 1 and grown[0][0] < 0.3 and grown[0][1] > 2.7, grown
    grown, _ = run(xyz, owner, RecoveryParams(extend_gap=5))
    assert len(grown) == 1 and grown[0][1] < 1.8, grown
    # a flange above: followed down to the pipe's end and up to the flange, not across it
    xyz = np.concatenate([pipe, rim, faces]).astype(np.float32)
    grown, _ = run(xyz, np.r_[np.ones(len(pipe), int), np.full(len(rim) + len(faces), 2)])
    assert len(grown) == 1 and grown[0][0] < 0.3 and 1.8 < grown[0][1] < 2.02, grown


def test_a_frames_points_near_a_pixel_are_those_a_scan_of_the_frame_finds(scene):
    from slicetrack.detection.track_fit import FramePoints

    cloud, result, _, _ = scene
    fp = FramePoints(cloud.xyz, result.mapping, result.offsets, result.indices)
    rng = np.random.default_rng(13)
    for frame in (1, result.mapping.frames // 2, result.mapping.frames):
        idx, col, row = fp.get(frame)
        for col0, row0, reach in [(rng.uniform(-20, result.mapping.width + 20), rng.uniform(-20, result.mapping.height + 20),
                                   rng.uniform(0, 80)) for _ in range(30)] + [(-500.0, 10.0, 5.0)]:
            want = np.sort(idx[(np.abs(col - col0) <= reach) & (np.abs(row - row0) <= reach)])
            assert np.array_equal(fp.near(frame, col0, row0, reach), want)


def _strip_tank():
    """The crop of ``tests/data/strip_tank_medium12.npz``: ``(xyz, mapping, offsets, indices, tracks)``."""
    return _crop("strip_tank_medium12.npz")


def test_variant_tracks_of_one_pipe_that_fail_alone_are_fitted_as_one():
    """Medium plant 12 at 3 % noise: the tracker followed the horizontal tank 29 (r 0.697 m, along x)
    as four variant tracks, over the same frames and one after another, each holding a band of its
    surface; each failed alone (flat, or tapering), and the tank was missed. Joined, they give it.
    (That was with the variant tracks' fits started at their strips' width, the arc rule alone and
    the boxes' width alone; with the circle start, the narrow-arc roundness and the frames' span,
    three of the four stand alone and are fused into the tank.)"""
    xyz, mapping, offsets, indices, tracks = _strip_tank()
    args = (xyz, np.zeros(3), mapping, offsets, indices)
    before = RecoveryParams(variant_circle_start=False, narrow_arc_round=0.0, variant_span=False)
    alone = recover_tracks(tracks, *args, params=replace(before, join_strips=False))
    assert alone.cylinders == [] and len(alone.failures) == len(tracks) == 4
    truth_mid = np.array([(6.59 + 12.26) / 2, 2.38, 1.30]) - mapping.origin

    def is_the_tank(rec, members):
        assert len(rec.cylinders) == 1
        c = rec.cylinders[0]
        assert abs(c.radius - 0.697) < 0.15 * 0.697 and angle_deg(c.p1 - c.p0, (1, 0, 0)) < 2.0, c
        assert c.orientation == "variant" and set(rec.cylinder_of_track) == members
        mid = (np.asarray(c.p0) + np.asarray(c.p1)) / 2
        assert np.linalg.norm((mid - truth_mid)[1:]) < 0.697 / 2

    joined = recover_tracks(tracks, *args, params=before)
    assert joined.failures == []
    is_the_tank(joined, {t.id for t in tracks})
    now = recover_tracks(tracks, *args, params=RecoveryParams(join_strips=False))
    assert len(now.failures) == 1 and "radius changes" in now.failures[0].reason
    is_the_tank(now, {t.id for t in tracks} - {now.failures[0].tracks[0][1]})
    is_the_tank(recover_tracks(tracks, *args), {t.id for t in tracks})     # and the join takes the fourth in


def test_variant_tracks_are_joined_where_their_boxes_meet_and_only_there(monkeypatch):
    import slicetrack.detection.strip_join as strip_join

    groups = []
    monkeypatch.setattr(strip_join, "recover_track",
                        lambda track, fp, *, params=None, sequence="", key=None, start=None: groups.append(key) or [])

    def strip(tid, frames, top, *, variant=True):
        n = len(frames)
        boxes = np.tile([100.0, top, 800.0, 6.0], (n, 1))
        return Track(tid, variant, np.asarray(frames), boxes, np.ones(n), np.ones(n, bool), None)

    tracks = [strip(1, [5, 6, 7], 200), strip(2, [6, 7, 8], 204),    # side by side, 4 px apart: one pipe
              strip(3, [10, 11], 203),                                 # 2 frames after 2 ends: joined too
              strip(4, [5, 6, 7], 300),                                # another pipe, 100 px across
              strip(5, [15, 16], 203),                                 # 6 frames after 3 ends: too far on
              strip(6, [12, 13], 300, variant=False)]                  # invariant tracks are not joined
    failed = [Recovered((("z", t.id),), None, np.zeros(0, np.int64), "flat") for t in tracks]
    strip_join.join_failed_strips(tracks, [], failed, None, sequence="z")
    assert groups == [(("z", 1), ("z", 2), ("z", 3))]
    # one failed member is enough; a group whose members all stood alone is left as it is
    from slicetrack.geometry.cylinder_fit import CylinderFit

    fit = CylinderFit(True, "", np.zeros(3), np.ones(3), 0.1, np.ones(1, bool), 0.001, 1)
    stood = [replace(f, fit=fit, reason="") for f in failed]
    groups.clear()
    strip_join.join_failed_strips(tracks[:3], stood[1:3], failed[:1], None, sequence="z")
    assert set(groups) == {(("z", 1), ("z", 2), ("z", 3))}      # (tried from each start)
    groups.clear()
    assert strip_join.join_failed_strips(tracks[:3], stood[:3], [], None, sequence="z") == (stood[:3], [])
    assert groups == []


@pytest.mark.parametrize("n", [1500, 6000])
def test_a_fit_on_the_convex_side_of_an_arc_is_replaced_by_the_pipe(n):
    """An arc seen from one side, fitted by a circle touching its crest from outside: the start
    mirrored through the crest gives the pipe. Above ``other_side_points`` points the mirrored
    start is tried on a subsample first; the pipe's fit is kept as it is."""
    from slicetrack.detection.track_fit import _other_side

    rng = np.random.default_rng(n)
    phi = rng.uniform(np.radians(30), np.radians(150), n)          # the upper third of the ring
    x = rng.uniform(0, 2.0, n)
    pts = np.c_[x, 0.3 * np.cos(phi), 0.3 * np.sin(phi)] + rng.normal(0, 0.002, (n, 3))
    rp = RecoveryParams()
    pipe = fit_cylinder(pts, axis=(1, 0, 0), centre=(0, 0, 0), radius=0.3)
    assert pipe.ok and abs(pipe.radius - 0.3) < 0.01
    assert _other_side(pipe, pts, rp) is pipe
    # a wrong fit: a circle of the same radius touching the crest from above
    from slicetrack.geometry.cylinder_fit import CylinderFit

    d = np.hypot(pts[:, 1], pts[:, 2] - 0.6) - 0.3
    inl = np.abs(d) <= 0.03
    outside = CylinderFit(True, "", np.array([0.0, 0.0, 0.6]), np.array([2.0, 0.0, 0.6]), 0.3, inl,
                          float(np.sqrt(np.mean(d[inl] ** 2))), int(inl.sum()))
    assert outside.n_inliers < 0.5 * pipe.n_inliers
    better = _other_side(outside, pts, rp)
    assert abs(better.radius - 0.3) < 0.01 and abs(better.p0[2] - 0.0) < 0.01 and abs(better.p0[1]) < 0.01


def test_a_circle_that_holds_points_deep_inside_is_refused():
    """At 10 % noise circles fitted through two rack pipes, or to the thick band of an I-beam's
    flange plate, passed every other check; a pipe's inside holds nothing but its noise."""
    from slicetrack.detection.recovery import reject_filled
    from slicetrack.geometry.cylinder_fit import CylinderFit

    rng = np.random.default_rng(7)
    r = 0.05
    pipe = cylinder_surface((0, 0, 0.0), (0, 0, 2.0), r, 20000.0, rng)
    pipe += rng.normal(0, 0.1 * r, pipe.shape)                        # 10 % noise
    # the run ends at an elbow: the bend's points enter the cylinder's continuation at its end
    bend = cylinder_surface((0, 0, 2.0), (0.5, 0, 2.0), r, 20000.0, rng)
    fit = fit_cylinder(pipe)
    assert fit.ok
    pts = np.concatenate([pipe, bend])
    one = Recovered((("z", 1),), fit, np.arange(len(pts)), orientation="invariant")
    kept, refused = reject_filled([one], pts)
    assert len(kept) == 1 and refused == []
    # a circle through the outer arcs of two pipes side by side, 8 cm either side of its axis
    a = cylinder_surface((-0.08, 0, 0.0), (-0.08, 0, 2.0), r, 20000.0, rng)
    b = cylinder_surface((0.08, 0, 0.0), (0.08, 0, 2.0), r, 20000.0, rng)
    two = np.concatenate([a, b])
    rho = np.hypot(two[:, 0], two[:, 1])
    band = np.abs(rho - 0.13) <= 0.013
    wide = CylinderFit(True, "", np.zeros(3), np.array([0, 0, 2.0]), 0.13, band, 0.004, int(band.sum()))
    kept, refused = reject_filled([replace(one, fit=wide, points=np.arange(len(two)))], two)
    assert kept == [] and refused[0].reason.startswith("filled")
    # and off, it stands
    kept, _ = reject_filled([replace(one, fit=wide, points=np.arange(len(two)))], two,
                            RecoveryParams(max_interior_share=0.0))
    assert len(kept) == 1


def test_a_second_fit_of_one_pipe_at_another_radius_is_refused():
    """Medium plant 12 at 10 % noise: two tracks each held the top and one side of the 0.1 m rack
    pipe 5, fitted at 0.096 and 0.078 m; fusion joins fits of one radius only, so both stood, and
    the weaker was a false detection. A reducer (two radii end to end) is no duplicate."""
    from slicetrack.detection.misfits import reject_coaxial_duplicates
    from slicetrack.geometry.cylinder_fit import CylinderFit

    def rec(tid, p0, p1, r, n):
        fit = CylinderFit(True, "", np.array(p0, float), np.array(p1, float), r, np.ones(n, bool), 0.004, n)
        return Recovered((("z", tid),), fit, np.arange(n), orientation="variant")

    pipe = rec(1, (2.44, 5.57, 3.27), (15.55, 5.57, 3.27), 0.096, 17736)          # the pair as found
    twice = rec(2, (0.28, 5.55, 3.25), (17.67, 5.54, 3.26), 0.078, 10206)
    beside = rec(3, (0.3, 5.92, 3.28), (17.7, 5.92, 3.28), 0.125, 9000)            # the next pipe of the rack
    kept, refused = reject_coaxial_duplicates([twice, beside, pipe])
    assert kept == [beside, pipe] and [r.tracks for r in refused] == [twice.tracks]
    assert "found twice" in refused[0].reason
    wide = rec(4, (0.0, 0, 0), (5.0, 0, 0), 0.1, 5000)
    narrow = rec(5, (5.1, 0, 0), (9.0, 0, 0), 0.06, 3000)                          # a reducer between them
    assert reject_coaxial_duplicates([wide, narrow]) == ([wide, narrow], [])
    assert reject_coaxial_duplicates([twice, pipe], RecoveryParams(coaxial_duplicates=False)) == ([twice, pipe], [])


def test_a_fit_through_points_another_cylinder_explains_is_refused():
    """Medium plant 12 at 3 % noise: a 0.8 m fit of r 0.25 m lay across a horizontal 0.25 m pipe,
    through points of that pipe's surface (0.56 of them); a neighbouring pipe, and a pipe that tees
    off the first, share almost none and stay."""
    from slicetrack.detection.misfits import on_surface, reject_shared_support
    from slicetrack.geometry.cylinder_fit import CylinderFit

    rng = np.random.default_rng(1)

    def surface(p0, p1, r, n):
        p0, p1 = np.array(p0, float), np.array(p1, float)
        a = (p1 - p0) / np.linalg.norm(p1 - p0)
        u = np.cross(a, [0, 0, 1.0] if abs(a[2]) < 0.9 else [1.0, 0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(a, u)
        t, phi = rng.uniform(0, 1, n), rng.uniform(0, 2 * np.pi, n)
        return p0 + np.outer(t, p1 - p0) + r * (np.outer(np.cos(phi), u) + np.outer(np.sin(phi), v))

    pipe_pts = surface((0, 0, 3), (10, 0, 3), 0.25, 6000)
    beside_pts = surface((0, 0.7, 3), (10, 0.7, 3), 0.2, 4000)
    tee_pts = surface((5, 0.25, 3), (5, 3, 3), 0.1, 2000)                       # starts on the pipe's side
    # the false fit: tilted across the pipe, its inliers half the pipe's points near x = 5, half clutter
    near = pipe_pts[np.abs(pipe_pts[:, 0] - 5) < 0.4][:300]
    clutter = rng.uniform([4.6, -0.6, 2.6], [5.4, 0.6, 3.4], (250, 3))
    xyz = np.concatenate([pipe_pts, beside_pts, tee_pts, near, clutter]).astype(np.float32)
    first = np.cumsum([0, len(pipe_pts), len(beside_pts), len(tee_pts), len(near) + len(clutter)])

    def rec(tid, k, p0, p1, r):
        idx = np.arange(first[k], first[k + 1])
        fit = CylinderFit(True, "", np.array(p0, float), np.array(p1, float), r, np.ones(len(idx), bool), 0.004,
                          len(idx))
        return Recovered((("z", tid),), fit, idx, orientation="invariant")

    pipe, beside = rec(1, 0, (0, 0, 3), (10, 0, 3), 0.25), rec(2, 1, (0, 0.7, 3), (10, 0.7, 3), 0.2)
    tee = rec(3, 2, (5, 0.25, 3), (5, 3, 3), 0.1)
    across = rec(4, 3, (4.7, -0.3, 2.7), (5.3, 0.3, 3.3), 0.25)
    assert on_surface(pipe.fit, xyz[pipe.points]).mean() > 0.99
    assert on_surface(pipe.fit, xyz[across.points]).mean() > 0.5
    kept, refused = reject_shared_support([across, tee, beside, pipe], xyz)
    assert kept == [tee, beside, pipe] and [r.tracks for r in refused] == [across.tracks]
    assert "another cylinder explains" in refused[0].reason
    assert reject_shared_support([across, pipe], xyz, RecoveryParams(max_shared_support=0.0)) == ([across, pipe], [])


def test_index_sets_are_numpys_unique_and_union():
    """The recovery's sets of point indices, by a sort instead of numpy's hashing (slow on millions)."""
    from slicetrack.detection.track_fit import union_indices, unique_indices

    rng = np.random.default_rng(0)
    for n in (0, 1, 5, 1000, 100000):
        a = rng.integers(0, max(n // 3, 1), n)
        u, first = np.unique(a, return_index=True)
        u2, first2 = unique_indices(a, return_index=True)
        assert np.array_equal(u, u2) and np.array_equal(first, first2) and u2.dtype == u.dtype
        assert np.array_equal(np.unique(a), unique_indices(a))
        b = rng.integers(0, 50, 7)
        assert np.array_equal(np.union1d(a, b), union_indices(a, b))


def test_the_points_between_the_slabs_are_every_point_no_slab_holds(scene):
    cloud, result, _, _ = scene
    m = result.mapping
    offsets, indices = between_slices(cloud.xyz, m)
    assert len(offsets) == m.frames + 1 and np.all(np.diff(offsets) >= 0)
    c = cloud.xyz.astype(np.float64) @ m.axis
    in_slab = np.zeros(len(c), bool)
    in_slab[result.indices] = True
    in_gap = np.zeros(len(c), bool)
    in_gap[indices] = True
    assert not np.any(in_slab & in_gap) and len(np.unique(indices)) == len(indices)
    # from frame 1's lower edge every point is in a slab or a gap, up to where a frame L + 1 would
    # begin (gap L lies past the last frame)
    covered = (c > m.frame_c(1) - m.half_width) & (c < m.frame_c(m.frames + 1) - m.half_width)
    assert np.all((in_slab | in_gap)[covered])
    for g in (1, m.frames // 2, m.frames - 1):
        cg = c[indices[offsets[g - 1]:offsets[g]]]
        assert np.all(cg > m.frame_c(g) + m.half_width) and np.all(cg < m.frame_c(g + 1) - m.half_width)
    # slabs that touch leave no gap
    touching = replace(m, half_width=m.interval / 2)
    assert len(between_slices(cloud.xyz, touching)[1]) == 0


def test_a_flange_that_lies_wholly_between_two_slabs_still_cuts_the_run():
    """A flange 2.4 cm long in the 3 cm between two slabs: the slabs see none of it, the points
    between them do (medium plant 12 at 3 % noise: a slab caught 6 points of a flange's ring, its
    gap 29 more, and two pipes on one line were one detection)."""
    rng = np.random.default_rng(8)
    pipe = cylinder_surface((1, 1, 0.1), (1, 1, 3.0), 0.05, 8000.0, rng)
    lo, hi = 2.038, 2.062                                     # frames at 2.0 and 2.1 end at 2.035 and 2.065
    rim = cylinder_surface((1, 1, lo), (1, 1, hi), 0.08, 40000.0, rng)
    rho, phi = np.sqrt(rng.uniform(0.05 ** 2, 0.08 ** 2, 600)), rng.uniform(0, 2 * np.pi, 600)
    faces = np.c_[1 + rho * np.cos(phi), 1 + rho * np.sin(phi), np.where(np.arange(600) % 2, lo, hi)]
    xyz = np.concatenate([pipe, rim, faces]).astype(np.float32)
    owner = np.r_[np.ones(len(pipe), int), np.full(len(rim) + len(faces), 2)]
    cloud = PointCloud(xyz)
    result = slice_cloud(cloud, params=SliceParams())
    m = result.mapping
    assert abs(m.frame_c(19) + m.half_width - 2.035) < 0.002          # the flange is in the gap
    assert not np.any(owner[result.indices] == 2)
    full = gt_track(result, xyz, owner, 1)

    def ends(params):
        rec = recover_tracks([full], xyz, cloud.origin, m, result.offsets, result.indices, params=params)
        return sorted((min(c.p0[2], c.p1[2]), max(c.p0[2], c.p1[2])) for c in rec.cylinders)

    cut = ends(RecoveryParams())
    assert len(cut) == 2 and cut[0][1] < 2.04 and cut[1][0] > 2.06, cut
    whole = ends(RecoveryParams(flanges_between_slabs=False))
    assert len(whole) == 1 and whole[0][1] - whole[0][0] > 2.5, whole


def test_a_run_that_went_on_into_an_elbow_stands_on_its_straight_part():
    """Medium plant 12 at 3 % noise: the run of a 0.56 m pipe of r 0.2 m above a flange went on into
    the first slices of the elbow at its top, and its fit tilted 7 degrees to hold them and was
    refused as out of round. Without its last 0.1 m it stands upright and round, ending where the
    pipe does (z 11.33)."""
    from slicetrack.detection.misfits import reject_out_of_round
    from slicetrack.detection.track_fit import fit_points

    d = np.load(Path(__file__).parent / "data" / "elbow_run_medium12.npz")
    xyz = d["xyz"]
    rp = RecoveryParams()
    rec = fit_points(np.arange(len(xyz)), xyz, (("z", 136),), "invariant", 0.9, rp,
                     axis=d["axis"], centre=d["p0"], radius=float(d["radius"]))
    assert rec.ok and angle_deg(rec.fit.axis, (0, 0, 1)) > 5
    kept, refused = reject_out_of_round([rec], xyz, replace(rp, end_trims=()))
    assert not kept and refused[0].reason.startswith("out of round")
    kept, refused = reject_out_of_round([rec], xyz, rp)
    assert len(kept) == 1 and not refused and kept[0].ok
    fit = kept[0].fit
    assert angle_deg(fit.axis, (0, 0, 1)) < 1 and abs(fit.radius - 0.2) < 0.01
    assert 11.30 < max(fit.p0[2], fit.p1[2]) < 11.40


def test_a_run_that_went_on_past_its_pipes_end_stands_without_it():
    """Medium plant 28 at 3 % noise: the track of a vertical pipe of r 0.15 m went on 0.34 m below
    the pipe's end into another object's points, which pulled its circle to 0.17 m and tilted it a
    degree: refused as out of round. Without its last 0.3 m it is the pipe (r 0.150 m, upright,
    ending at z 0.655 here), though its axis turned only 1.1 degrees and its radius by 12 %."""
    from slicetrack.detection.misfits import reject_out_of_round
    from slicetrack.detection.track_fit import fit_points

    d = np.load(Path(__file__).parent / "data" / "run_past_end_medium28.npz")
    xyz = d["xyz"]
    rp = RecoveryParams()
    rec = fit_points(np.arange(len(xyz)), xyz, (("z", 96),), "invariant", 0.9, rp,
                     axis=d["axis"], centre=d["p0"], radius=float(d["radius"]))
    assert rec.ok and rec.fit.radius > 0.165
    kept, refused = reject_out_of_round([rec], xyz, replace(rp, end_trims=(0.1, 0.2)))
    assert not kept and refused[0].reason.startswith("out of round")
    kept, refused = reject_out_of_round([rec], xyz, rp)
    assert len(kept) == 1 and not refused
    fit = kept[0].fit
    assert abs(fit.radius - 0.15) < 0.005 and angle_deg(fit.axis, (0, 0, 1)) < 0.5
    centre = (fit.p0 + fit.p1) / 2
    assert np.hypot(centre[0] - 0.748, centre[1] - 0.770) < 0.01
    assert 0.6 < min(fit.p0[2], fit.p1[2]) < 0.72


def test_trimming_an_end_does_not_make_a_box_round():
    """A box's fit stays refused: trimming its ends leaves its axis where it was."""
    from slicetrack.detection.misfits import reject_out_of_round
    from slicetrack.detection.track_fit import fit_points
    from slicetrack.geometry.sampling import box_surface

    rng = np.random.default_rng(12)
    xyz = box_surface((0.8, 0.8, 0.0), (1.2, 1.2, 1.0), 4000.0, rng)
    xyz = xyz[(np.abs(xyz[:, 2] - 0.5) < 0.499)]             # the side faces
    rp = RecoveryParams()
    rec = fit_points(np.arange(len(xyz)), xyz, (("z", 1),), "invariant", 0.9, rp)
    assert rec.ok                                           # a circle through its four faces
    kept, refused = reject_out_of_round([rec], xyz, rp)
    assert not kept and len(refused) == 1


def _track_points_reference(track, fp, margin, grow):
    """track_points as it was: every frame's box, numpy's unique, each point's first frame in the track."""
    out, fr = [], []
    for f, (left, top, w, h) in zip(track.frames.tolist(), track.boxes):
        idx, col, row = fp.get(int(f))
        mx, my = margin + grow * w, margin + grow * h
        inside = (col >= left - 1 - mx) & (col < left - 1 + w + mx) & (row >= top - 1 - my) & (row < top - 1 + h + my)
        out.append(idx[inside].astype(np.int64))
        fr.append(np.full(int(inside.sum()), int(f), np.int64))
    idx, first = np.unique(np.concatenate(out), return_index=True)
    return idx, np.concatenate(fr)[first]


def test_track_points_are_each_point_once_with_its_first_frame():
    """One sort of indices that carry their frame: the points in a track's boxes, each once, with the
    first of its frames in the track's order, also where a joined track repeats frames."""
    from slicetrack.detection.track_fit import FramePoints, track_points

    pts = cylinder_surface((0, 0, 0), (0, 0, 2), 0.2, 16000, np.random.default_rng(3))
    pts = np.r_[pts, np.random.default_rng(4).uniform(-1, 1, (20000, 3)) + (0, 0, 1)]
    cloud = PointCloud(pts.astype(np.float32), np.zeros(3))
    result = slice_cloud(cloud, params=SliceParams())
    m = result.mapping
    fp = FramePoints(cloud.xyz, m, result.offsets, result.indices)
    frames = np.arange(3, m.frames - 2)
    boxes = np.tile([m.width / 2 - 30, m.height / 2 - 30, 60.0, 60.0], (len(frames), 1))
    for fr, bx in ((frames, boxes), (np.r_[frames, frames[2:6]], np.r_[boxes, boxes[2:6] + 7])):
        t = Track(1, False, fr, bx, np.ones(len(fr)), np.ones(len(fr), bool), None)
        for margin, grow in ((1, 0.0), (2, 1.0)):
            want_idx, want_fr = _track_points_reference(t, fp, margin, grow)
            idx, pf = track_points(t, fp, margin=margin, grow=grow, frames=True)
            assert len(idx) > 1000 and idx.dtype == np.int32 and pf.dtype == np.int32
            np.testing.assert_array_equal(idx, want_idx)
            np.testing.assert_array_equal(pf, want_fr)
            np.testing.assert_array_equal(track_points(t, fp, margin=margin, grow=grow), want_idx)
        if len(fr) > len(frames):                          # the repeated frames' points, at their first
            assert np.isin(pf, frames[2:6]).sum() > 100


def test_recovered_points_are_kept_in_32_bits_when_every_index_fits():
    key = (("z", 1),)
    r = Recovered(key, None, np.array([5, 2**31 - 1], np.int64), "why")
    assert r.points.dtype == np.int32 and r.points.tolist() == [5, 2**31 - 1]
    assert Recovered(key, None, np.array([3, 2**31], np.int64), "why").points.dtype == np.int64
    assert Recovered(key, None, np.zeros(0, np.int64), "why").points.dtype == np.int32
    assert Recovered(key, None, np.array([1, 2], np.int32), "why").points.dtype == np.int32


def test_frames_ordered_by_row_give_the_points_a_frame_read_whole_gives():
    """The slicer orders each frame by pixel row, and the recovery reads a box's rows only; a
    points.npz of frames in another order is read whole: the same points either way, also for
    boxes and probes over the image's edges."""
    from slicetrack.detection.track_fit import FramePoints, track_points

    rng = np.random.default_rng(8)
    pts = cylinder_surface((0, 0, 0), (0, 0, 2), 0.3, 20000, rng)
    pts = np.r_[pts, rng.uniform(-1, 1, (30000, 3)) + (0, 0, 1)]
    cloud = PointCloud(pts.astype(np.float32), np.zeros(3))
    result = slice_cloud(cloud, params=SliceParams())
    m = result.mapping
    shuffled = result.indices.copy()
    for f in range(1, m.frames + 1):
        a, b = result.offsets[f - 1], result.offsets[f]
        shuffled[a:b] = rng.permutation(shuffled[a:b])
    ordered = FramePoints(cloud.xyz, m, result.offsets, result.indices)
    whole = FramePoints(cloud.xyz, m, result.offsets, shuffled)
    frames = np.arange(2, m.frames)
    assert all(ordered.rows(int(f)) is not None for f in frames)
    assert all(whole.rows(int(f)) is None for f in frames if result.offsets[f] - result.offsets[f - 1] > 1)
    for box in ([m.width / 2 - 40, m.height / 2 - 25, 80.0, 50.0], [-5.0, -3.0, m.width + 10.0, 12.0],
                [m.width - 6.0, m.height - 4.0, 20.0, 20.0], [3.0, 3.0, 1.0, 1.0]):
        t = Track(1, False, frames, np.tile(box, (len(frames), 1)), np.ones(len(frames)),
                  np.ones(len(frames), bool), None)
        for margin, grow in ((1, 0.0), (2, 0.5)):
            a, fa = track_points(t, ordered, margin=margin, grow=grow, frames=True)
            b, fb = track_points(t, whole, margin=margin, grow=grow, frames=True)
            np.testing.assert_array_equal(a, b)
            np.testing.assert_array_equal(fa, fb)
    assert len(track_points(Track(1, False, frames, np.tile([1.0, 1.0, m.width, m.height], (len(frames), 1)),
                                  np.ones(len(frames)), np.ones(len(frames), bool), None), ordered)) > 10000
    found = 0
    for f in (2, m.frames // 2, m.frames - 1):
        for col, row, reach in [(rng.uniform(-30, m.width + 30), rng.uniform(-30, m.height + 30), rng.uniform(0, 90))
                                for _ in range(40)]:
            got = ordered.near(f, col, row, reach)
            np.testing.assert_array_equal(got, whole.near(f, col, row, reach))
            found += len(got)
    assert found > 1000


@pytest.mark.parametrize("bad", [dict(narrow_arc_round=-0.1), dict(radius_change_band=0.0), dict(margin=-1),
                                 dict(join_cover=0.0), dict(other_side_points=10), dict(max_two_face_ratio=-1.0),
                                 dict(two_face_true_arc=0.5), dict(refit_across_gaps=-0.5),
                                 dict(refit_keep_inliers=1.5), dict(refit_min_change=-0.1), dict(refit_max_growth=0.5),
                                 dict(head_drop=-0.1), dict(head_drop=1.0)])
def test_recovery_params_refuse_bad_values_naming_them(bad):
    from slicetrack.errors import ParameterError

    with pytest.raises(ParameterError, match=next(iter(bad))):
        RecoveryParams(**bad)


def _rack_case(name):
    """One of the rack pipes' cases of ``flange_cases_rack_pipes.npz`` (points from the fit's
    ``p0``, the slabs' and the gaps' marked) and a fit of its run."""
    from slicetrack.geometry.cylinder_fit import CylinderFit

    d = np.load(Path(__file__).parent / "data" / "flange_cases_rack_pipes.npz")
    pts = d[f"{name}__points"].astype(np.float64)
    fit = CylinderFit(True, "", np.zeros(3), d[f"{name}__axis"] * float(d[f"{name}__length"]),
                      float(d[f"{name}__radius"]), np.ones(len(pts), bool), float(d[f"{name}__rms"]), len(pts))
    return pts, d[f"{name}__gap"], fit


def test_a_horizontal_pipes_flange_is_found_with_the_points_between_the_slabs():
    """Medium plant 27 at 3 % noise, a rack pipe of r 0.065 m along z slices with a flange 0.65 m
    from here: the slabs hold the pipe's surface and the flange's wider rim at different angles
    around the axis (5 sectors of the ring where the pipe was seen in 9), and the two pipes were one
    detection. With the gaps' points both are seen as the scanners saw them."""
    pts, gap, fit = _rack_case("flange_across_gaps")
    assert len(flange_breaks(fit, pts[~gap], must_end=True, surface_rms=fit.rms)) == 0
    brk = flange_breaks(fit, pts, must_end=True, surface_rms=fit.rms)
    assert len(brk) >= 1 and np.all(np.abs(brk - 0.65) <= 0.03), brk


def test_two_parallel_neighbours_are_no_ring_and_a_column_face_is_no_flange():
    """Medium plant 27: the rack pipes on both sides of a 17 m pipe, 0.17 m from its axis, made a
    concentric ring in one bin, and the pipe was cut at 11 m; their surfaces go on along it, a
    flange's ring ends. Medium plant 28: the face of the rack's column beside a 0.25 m pipe is a
    plane across its axis, as thin along it as the noise; the flange further along that pipe's
    line (its rim is 12 cm long) still cuts it."""
    pts, gap, fit = _rack_case("rack_neighbours")
    slab = pts[~gap]
    assert np.allclose(flange_breaks(fit, slab), [0.425])
    assert len(flange_breaks(fit, slab, must_end=True)) == 0
    pts, _, fit = _rack_case("column_face")
    assert np.allclose(flange_breaks(fit, pts, must_end=True), [0.825])
    assert len(flange_breaks(fit, pts, must_end=True, surface_rms=fit.rms)) == 0
    pts, _, fit = _rack_case("rack_flange")
    assert np.allclose(flange_breaks(fit, pts, must_end=True, surface_rms=fit.rms), [0.825])


def test_a_beam_under_a_pipe_is_no_flange_and_flanges_seen_on_one_side_still_are():
    """Medium plant 27: the I-beam a 4 cm rack pipe rests on, 0.7 m from the pipe's end, made a
    tight ring below it (4 sectors, at one distance): its edges lie on a line across the axis, a
    flange's rim on its circle."""
    pts, _, fit = _rack_case("beam_under_pipe")
    assert np.allclose(flange_breaks(fit, pts, must_end=True, surface_rms=fit.rms), [0.725])
    assert len(flange_breaks(fit, pts, must_end=True, surface_rms=fit.rms, not_flat=True)) == 0
    for name, at in (("flange_across_gaps", 0.65), ("rack_flange", 0.825)):
        pts, _, fit = _rack_case(name)
        brk = flange_breaks(fit, pts, must_end=True, surface_rms=fit.rms, not_flat=True)
        assert len(brk) >= 1 and np.all(np.abs(brk - at) <= 0.03), (name, brk)


def test_a_tracks_points_in_the_gaps_are_those_inside_its_boxes_beside_its_frames(scene):
    """``FramePoints.gaps_of``: gap g's box holds the track's boxes of frames g and g + 1."""
    from slicetrack.detection.track_fit import FramePoints

    cloud, result, owner, _ = scene
    m = result.mapping
    xyz = cloud.xyz
    between = between_slices(xyz, m)
    fp = FramePoints(xyz, m, result.offsets, result.indices, between=between)
    track = gt_track(result, xyz, owner, 3, variant=True)              # the horizontal pipe
    got = fp.gaps_of(track, margin=1, grow=0.5)
    boxes = dict(zip(track.frames.tolist(), track.boxes))
    want = []
    for g in range(int(track.frames[0]) - 1, int(track.frames[-1]) + 1):
        have = [boxes[f] for f in (g, g + 1) if f in boxes]
        if not have or not 1 <= g <= m.frames:
            continue
        b = np.array(have)
        left, top = b[:, 0].min(), b[:, 1].min()
        w, h = (b[:, 0] + b[:, 2]).max() - left, (b[:, 1] + b[:, 3]).max() - top
        idx = between[1][between[0][g - 1]:between[0][g]].astype(np.int64)
        p = xyz[idx].astype(np.float64)
        col = np.floor((p @ m.u - m.a_min) / m.pixel)
        row = np.floor((m.b_max - p @ m.v) / m.pixel)
        mx, my = 1 + 0.5 * w, 1 + 0.5 * h
        inside = ((col >= left - 1 - mx) & (col < left - 1 + w + mx) & (row >= top - 1 - my)
                  & (row < top - 1 + h + my))
        want.append(idx[inside])
    want = np.unique(np.concatenate(want))
    assert len(want) > 100 and np.array_equal(got, want)
    assert np.mean(owner[got] == 3) > 0.5                            # mostly the pipe's own points
    assert len(FramePoints(xyz, m, result.offsets, result.indices).gaps_of(track)) == 0


def test_the_points_around_an_axis_are_those_of_the_slabs_and_gaps_within_reach(scene):
    """``FramePoints.around``: every point of a slab or a gap within ``reach`` of a fit's axis, over
    its length and ``beyond`` past its ends, read frame by frame in rectangles of pixels; the same
    points as measuring every point of the slabs and gaps, for a level, an oblique and a vertical
    axis (the scene's three cylinders), with and without the gaps, and from frames not ordered by
    row (read whole)."""
    from slicetrack.detection.cylinder_checks import axial_radial
    from slicetrack.detection.track_fit import FramePoints
    from slicetrack.geometry.cylinder_fit import CylinderFit

    cloud, result, _, cyls = scene
    m = result.mapping
    xyz = cloud.xyz
    between = between_slices(xyz, m)
    sliced = np.unique(result.indices.astype(np.int64))
    gaps = np.unique(between[1].astype(np.int64))
    rng = np.random.default_rng(3)
    shuffled = result.indices.copy()
    for f in range(1, m.frames + 1):
        lo, hi = result.offsets[f - 1], result.offsets[f]
        shuffled[lo:hi] = rng.permutation(shuffled[lo:hi])
    unordered = FramePoints(xyz, m, result.offsets, shuffled)
    assert any(unordered.rows(f) is None for f in range(1, m.frames + 1))
    for a, b, r in cyls:
        fit = CylinderFit(ok=True, reason="", p0=np.asarray(a, float), p1=np.asarray(b, float), radius=r)
        reach = 2.2 * r + 0.02
        for source, pool in ((FramePoints(xyz, m, result.offsets, result.indices, between=between),
                              np.union1d(sliced, gaps)),
                             (FramePoints(xyz, m, result.offsets, result.indices), sliced), (unordered, sliced)):
            t, off, _ = axial_radial(np.asarray(xyz[pool], np.float64), fit)
            want = pool[(off <= reach) & (t >= -0.05) & (t <= fit.length + 0.05)]
            got = source.around(fit, reach=reach)
            assert len(want) > 200 and np.array_equal(got, want), (a, b, len(got), len(want))


def _two_level_pipes_and_flange(rng, *, r=0.2, rf=0.32, yf=3.5, noise=0.03):
    """Two pipes of radius ``r`` end to end along y at x = 0, z = 1.55 (y 0.5 to ``yf`` to 6.5) and
    the flange between them (rim of radius ``rf``, 0.1 m long, and its faces), seen from -x (over
    180 degrees) with ``noise`` radii of noise, over a floor at z = 1, sliced along z; and a track
    of the middle three of the seven slabs the pipes and flange cross: the tracker follows a level
    pipe's strip in the slabs that hold it best (medium plant 31 at 3 %: its tracks of the 0.2 m
    pipes 17 and 18 held two and three of the flange's). Returns ``(xyz, slicing result, track)``."""
    from slicetrack.detection.track_fit import trimmed_track

    rim = cylinder_surface((0.0, yf - 0.05, 1.55), (0.0, yf + 0.05, 1.55), rf, 6000.0, rng)
    n = 3000
    rho, phi = np.sqrt(rng.uniform(r ** 2, rf ** 2, n)), rng.uniform(0, 2 * np.pi, n)
    faces = np.c_[rho * np.cos(phi), np.where(np.arange(n) % 2, yf - 0.05, yf + 0.05), 1.55 + rho * np.sin(phi)]
    xyz, result, track = _pipe_along_y(rng, r, y=(0.5, 6.5), density=3000.0, arc=(-90, 90), noise=noise,
                                       extra=[rim, faces])
    assert len(track.frames) == 7
    return xyz, result, trimmed_track(track, 2, 2)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_a_level_runs_flange_is_read_from_all_the_points_around_its_axis(seed):
    """``flanges_around_across``: a track of three of the seven slabs two level 0.2 m pipes on one
    line and their flange cross sees the flange's rim in a few sectors only among its points, and
    the two pipes were fitted as one run across it; with every point of the slabs and gaps around
    the axis the run is cut at the flange."""
    xyz, result, track = _two_level_pipes_and_flange(np.random.default_rng(seed))
    args = (xyz, np.zeros(3), result.mapping, result.offsets, result.indices)

    def spans(params):
        return sorted((min(c.p0[1], c.p1[1]), max(c.p0[1], c.p1[1]))
                      for c in recover_tracks([track], *args, params=params).cylinders)

    blind = spans(RecoveryParams(flanges_around_across=False))
    assert len(blind) == 1 and blind[0][0] < 3.0 and blind[0][1] > 4.0, blind
    cut = spans(RecoveryParams())
    assert len(cut) == 2, cut
    assert cut[0][1] == pytest.approx(3.45, abs=0.1) and cut[1][0] == pytest.approx(3.55, abs=0.1), cut
    assert cut[0][0] < 0.7 and cut[1][1] > 6.3, cut


def _crop(name: str):
    """A crop of a detection in ``tests/data``: its points in mm from ``base`` with their frames, its
    ``slices.json`` and its variant tracks' rows (frame, id, box): ``(xyz, mapping, offsets, indices,
    tracks)``."""
    import json

    from slicetrack.slicing.mapping import SliceMapping

    d = np.load(Path(__file__).parent / "data" / name)
    xyz = (d["mm"] / 1000.0 + d["base"]).astype(np.float32)
    mapping = SliceMapping.from_json(json.loads(str(d["slices"])))
    frames = d["frames"].astype(np.int64)
    indices = np.argsort(frames, kind="stable")
    offsets = np.searchsorted(frames[indices], np.arange(mapping.frames + 1) + 0.5).astype(np.int64)
    offsets[0] = 0
    rows = d["tracks"].astype(np.float64)
    tracks = []
    for tid in np.unique(rows[:, 1]).astype(int):
        r = rows[rows[:, 1] == tid]
        r = r[np.argsort(r[:, 0])]
        n = len(r)
        tracks.append(Track(int(tid), True, r[:, 0].astype(np.int64), r[:, 2:6], np.full(n, 0.99),
                            np.ones(n, bool), None))
    return xyz, mapping, offsets, indices, tracks


def test_a_strip_track_over_two_objects_is_fitted_in_two_parts():
    """Medium plant 26 at 3 % noise: the track of the 0.4 m pipe 90 (along y, 6.11 m) held it over
    frames 97-101, then followed its elbow and the 0.125 m pipe 94 beyond (along x, 0.96 m higher)
    over frames 102-110; the fit of all 14 frames (r 2.79 m) was refused as several objects. Cut
    where its boxes change most, the parts give both pipes."""
    xyz, mapping, offsets, indices, tracks = _crop("two_objects_medium26.npz")
    assert len(tracks) == 1 and len(tracks[0].frames) == 14
    args = (xyz, np.zeros(3), mapping, offsets, indices)
    whole = recover_tracks(tracks, *args, params=RecoveryParams(split_strips=False))
    assert whole.cylinders == [] and "several objects" in whole.failures[0].reason
    split = recover_tracks(tracks, *args)
    assert len(split.cylinders) == 2, [f.reason for f in split.failures]
    for (p0, p1, r), c in zip((((8.210, 1.496, 9.813), (8.210, 7.610, 9.813), 0.4),
                               ((9.660, 5.513, 10.770), (4.420, 5.513, 10.770), 0.125)),
                              sorted(split.cylinders, key=lambda c: -c.radius)):
        p0, p1 = np.array(p0) - mapping.origin, np.array(p1) - mapping.origin
        axis = (p1 - p0) / np.linalg.norm(p1 - p0)
        assert abs(c.radius - r) < 0.03 * r and angle_deg(np.asarray(c.p1) - c.p0, axis) < 1.0, c
        for end in (c.p0, c.p1):                                       # on the truth's axis
            assert np.linalg.norm(np.cross(np.asarray(end) - p0, axis)) < 0.02, c
    big = max(split.cylinders, key=lambda c: c.radius)
    assert 5.8 < np.linalg.norm(np.asarray(big.p1) - big.p0) < 6.4                # truth: 6.11 m


def test_stray_inliers_far_along_the_axis_do_not_stretch_a_fit():
    """A 0.125 m pipe 1.6 m long and, 1.4 m further on its line, a patch of a wall's points that lie
    on its surface (medium plant 12 at 3 %: the fit came out 3.55 m long against the pipe's 1.23 m).
    The patch is left out of the fit's ends; a far part holding a tenth of the inliers (a pipe seen
    again past an occlusion) is not."""
    from slicetrack.detection.track_fit import fit_points

    rng = np.random.default_rng(26)
    pipe = cylinder_surface((0.0, 0.0, 0.0), (1.6, 0.0, 0.0), 0.125, 3000.0, rng)
    pipe = pipe[pipe[:, 2] > -0.03]                                           # the side the scanner sees
    pipe += rng.normal(0.0, 0.003, pipe.shape)

    def patch(n):
        ang = rng.uniform(0.3, 1.2, n)
        return np.stack([rng.uniform(3.0, 3.1, n), 0.125 * np.cos(ang), 0.125 * np.sin(ang)], axis=1)

    rp = RecoveryParams()
    for far, stays in ((patch(int(0.02 * len(pipe))), False), (patch(int(0.12 * len(pipe))), True)):
        xyz = np.vstack([pipe, far])
        idx = np.arange(len(xyz))
        kept = fit_points(idx, xyz, (("z", 1),), "variant", 0.9, rp, axis=(1, 0, 0), centre=(0, 0, 0), radius=0.125)
        plain = fit_points(idx, xyz, (("z", 1),), "variant", 0.9, replace(rp, stray_share=0.0), axis=(1, 0, 0),
                           centre=(0, 0, 0), radius=0.125)
        assert kept.ok and plain.ok
        assert plain.fit.length > 3.0
        if stays:
            assert kept.fit.length > 3.0
        else:
            assert 1.5 < kept.fit.length < 1.65 and kept.fit.n_inliers < plain.fit.n_inliers
            assert not kept.fit.inliers[len(pipe):].any()


def test_a_wide_pipes_run_fitted_a_little_wider_than_its_size_is_still_cut_at_its_flange():
    """Medium plant 26 at 3 % noise: two 0.3 m pipes on one line, fitted as one run of 0.302 m, were
    not cut at their flange: only runs up to 0.3 m were. Built as the synthesiser builds a flange
    (the rim r + max(2.5 cm, 0.6 r) across and max(4 cm, r / 2) long, and its two faces)."""
    from slicetrack.detection.track_fit import _split, fit_points

    rng = np.random.default_rng(26)
    r = 0.302
    r_f, half = r + max(0.025, 0.6 * r), max(0.04, 0.5 * r) / 2
    pipe = np.concatenate([cylinder_surface((0, 0, 0.0), (0, 0, 1 - half), r, 3000.0, rng),
                           cylinder_surface((0, 0, 1 + half), (0, 0, 2.0), r, 3000.0, rng)])
    rim = cylinder_surface((0, 0, 1 - half), (0, 0, 1 + half), r_f, 3000.0, rng)
    rho, phi = np.sqrt(rng.uniform(r ** 2, r_f ** 2, 3000)), rng.uniform(0, 2 * np.pi, 3000)
    faces = np.c_[rho * np.cos(phi), rho * np.sin(phi), np.where(np.arange(3000) % 2, 1 - half, 1 + half)]
    xyz = np.concatenate([pipe, rim, faces])
    xyz += rng.normal(0, 0.01 * r, xyz.shape)
    rp = RecoveryParams()
    rec = fit_points(np.arange(len(xyz)), xyz, (("z", 1),), "invariant", 0.9, rp, axis=(0, 0, 1),
                     centre=(0, 0, 0), radius=r)
    assert rec.ok and 0.3 < rec.fit.radius < 0.31
    everything = np.arange(len(xyz))
    assert len(_split(rec, everything, xyz, replace(rp, max_flange_pipe_radius=0.3))) == 1
    pieces = _split(rec, everything, xyz, rp)
    assert len(pieces) == 2
    ends = sorted(sorted((p.fit.p0[2], p.fit.p1[2])) for p in pieces)
    assert ends[0][1] < 1 - half + 0.02 and ends[1][0] > 1 + half - 0.02 and ends[0][0] < 0.05 and ends[1][1] > 1.95


def test_a_circle_through_a_rack_pipe_and_its_thin_neighbour_is_fitted_again_on_the_pipe():
    """Medium plant 27 at 3 % noise (every fourth point of the track's boxes, relative to its fit's
    start): the 0.2 m rack pipe 7 and the 0.03 m pipe beside it were fitted as one circle of
    r 0.219 m, centred 0.4 m off the pipe's axis; the pipe's arc alone fits a circle of 0.256 m,
    larger than the fit, and a bar of 0.9 times the fit's radius kept the circle through both."""
    from slicetrack.detection.track_fit import _one_object

    d = np.load(Path(__file__).parent / "data" / "rack_pipe_and_thin_neighbour_medium27.npz")
    pts = d["mm"] / 1000.0
    rp = RecoveryParams()
    fit = fit_cylinder(pts, axis=d["axis"], centre=np.zeros(3), radius=float(d["radius"]), params=rp.fit)
    assert fit.ok and 0.21 < fit.radius < 0.23
    assert _one_object(fit, pts, replace(rp, max_part_radius=0.9)) is None
    again, keep = _one_object(fit, pts, rp)
    assert abs(again.radius - 0.2) < 0.01 and angle_deg(again.axis, (1, 0, 0)) < 0.5
    truth = np.array([0.0, 6.201 - 6.5869, 3.360 - 3.2483])       # pipe 7's axis, from the fit's start
    off = again.p0 - truth
    assert np.hypot(off[1], off[2]) < 0.01 and keep.sum() < len(pts)


def test_a_line_of_points_is_no_pipe():
    """A fit thinner than ``min_radius`` is refused (the large plant of seed 12: a part of a strip
    track fitted at r 0.005 m on 42 inliers over 4.7 m); the synthesiser's thinnest pipe stands."""
    from slicetrack.detection.track_fit import fit_points

    rng = np.random.default_rng(4)
    for r, stands in ((0.005, False), (0.02, True)):
        xyz = cylinder_surface((0, 0, 0.0), (4.7, 0, 0.0), r, 40.0 / (2 * np.pi * r * 4.7) * 10, rng)
        xyz += rng.normal(0, 0.0005, xyz.shape)
        rec = fit_points(np.arange(len(xyz)), xyz, (("z", 1),), "variant", 0.9, RecoveryParams(), axis=(1, 0, 0),
                         centre=(0, 0, 0), radius=r)
        assert rec.fit is not None and rec.fit.ok and abs(rec.fit.radius - r) < 0.3 * r
        assert rec.ok == stands, rec.reason
        if not stands:
            assert "a line of points" in rec.reason
    from slicetrack.errors import ParameterError

    with pytest.raises(ParameterError):
        RecoveryParams(min_radius=-0.01)


@pytest.mark.parametrize("r, rb, noise, scale", [(0.125, 0.025, 0.03, 0.95), (0.125, 0.025, 0.03, 0.92),
                                                 (0.125, 0.025, 0.05, 1.0)])
def test_the_tail_of_a_tees_collar_is_no_flange_and_a_flange_still_is(r, rb, noise, scale):
    """Medium plant 28 at 3 % noise: a 0.125 m pipe was cut at its tee. Measured from a fit a little
    narrow, or at 5 % noise, the collar's tail and its branch reach past the 1.25 radii rings are
    looked from, and ring in every sector; but most of the collar lies just inside them."""
    rng = np.random.default_rng(28)
    pipe, tee = _tee(r, rb, noise, rng)
    fit = fit_cylinder(pipe)
    fit = replace(fit, radius=fit.radius * scale)
    rules = dict(must_end=True, not_flat=True)
    assert len(flange_breaks(fit, tee, **rules)) >= 1             # what the rule is for
    assert len(flange_breaks(fit, tee, **rules, not_collar=True)) == 0
    flange = np.concatenate([pipe, _flange_ring(r, rng, noise=noise)])
    brk = flange_breaks(fit, flange, **rules, not_collar=True)
    assert len(brk) >= 1 and np.all(np.abs(fit.p0[2] + brk * fit.axis[2] - 1.0) < 0.08), brk


def test_a_ring_that_is_no_flange_at_the_pieces_radius_does_not_cut_the_run():
    """Medium plant 28 at 3 %: a 0.125 m pipe, fitted at 0.114 m through the elbow at its end, was
    cut at its tee's collar, which stood at 1.25 of that radius; each piece came out at 0.125 m.
    Measured again from the pieces' radius the collar is no flange, and the run stays whole."""
    from slicetrack.detection.track_fit import _split, fit_points

    rng = np.random.default_rng(64)
    r = 0.125
    pipe, tee = _tee(r, 0.025, 0.03, rng)
    rp = replace(RecoveryParams(), flange_not_collar=False)   # the other rule would refuse this ring too
    rec = fit_points(np.arange(len(tee)), tee, (("z", 1),), "invariant", 0.9, rp, axis=(0, 0, 1),
                     centre=(0, 0, 0), radius=r)
    assert rec.ok and abs(rec.fit.radius - r) < 0.005
    narrow = replace(rec, fit=replace(rec.fit, radius=0.114))   # the run's fit through its elbow
    everything = np.arange(len(tee))
    cut = _split(narrow, everything, tee, replace(rp, flanges_at_piece_radius=False))
    assert len(cut) == 2 and all(abs(p.fit.radius - r) < 0.006 for p in cut)
    (whole,) = _split(narrow, everything, tee, rp)
    assert whole.ok and abs(whole.fit.radius - r) < 0.006 and whole.fit.length > 1.9
    # a flange at the same place still cuts it
    xyz = np.concatenate([pipe, _flange_ring(r, rng, noise=0.03)])
    rec = fit_points(np.arange(len(xyz)), xyz, (("z", 1),), "invariant", 0.9, rp, axis=(0, 0, 1),
                     centre=(0, 0, 0), radius=r)
    assert len(_split(replace(rec, fit=replace(rec.fit, radius=0.114)), np.arange(len(xyz)), xyz, rp)) == 2


def test_a_wide_run_too_short_for_its_radius_is_followed_and_a_short_pipe_is_not():
    """Medium plant 30 at 3 %: a vessel of r 1.96 m was tracked over a few slices only, and its fit,
    shorter than its radius, was refused. Such a run is followed past its track as a longer one is
    (``extend_short``); a run shorter than ``min_length`` is not."""
    rng = np.random.default_rng(30)
    vessel = cylinder_surface((2, 2, 0.2), (2, 2, 2.8), 0.6, 3000.0, rng)
    vessel += rng.normal(0, 0.003, vessel.shape)
    pipe = cylinder_surface((4, 2, 0.2), (4, 2, 2.8), 0.06, 8000.0, rng)
    pipe += rng.normal(0, 0.0006, pipe.shape)
    xyz = np.concatenate([vessel, pipe]).astype(np.float32)
    owner = np.r_[np.ones(len(vessel), int), np.full(len(pipe), 2)]
    result = slice_cloud(PointCloud(xyz), params=SliceParams())
    args = (xyz, np.zeros(3), result.mapping, result.offsets, result.indices)

    def held(tid, lo, hi):
        full = gt_track(result, xyz, owner, tid)
        z = np.array([np.median(xyz[result.indices[result.offsets[f - 1]:result.offsets[f]], 2]) for f in full.frames])
        keep = np.flatnonzero((z > lo) & (z < hi))
        return Track(tid, False, full.frames[keep], full.boxes[keep], full.scores[keep], full.online[keep], None)

    wide = held(1, 1.2, 1.65)                                  # 4 frames: a 0.37 m fit of a 0.6 m radius
    assert len(wide.frames) == 4
    off = recover_tracks([wide], *args, params=RecoveryParams(extend_short=False))
    assert not off.cylinders and "length" in off.failures[0].reason
    on = recover_tracks([wide], *args)
    (c,) = on.cylinders
    assert min(c.p0[2], c.p1[2]) < 0.3 and max(c.p0[2], c.p1[2]) > 2.7 and abs(c.radius - 0.6) < 0.02
    short = held(2, 1.2, 1.4)                                  # 2 frames of the thin pipe: under 0.3 m
    assert not recover_tracks([short], *args).cylinders


def test_a_circle_through_a_rack_pipe_and_its_neighbours_does_not_refuse_the_pipe():
    """Medium plant 29 at 3 %: a 17 m fit of r 0.53 m through a 0.25 m rack pipe's upper arc, its
    neighbour and the beams under them held more inliers than the pipe's own fit, and the check of
    shared support refused the pipe. The pipe's inliers lie on the big circle, and the big circle's
    on the pipe by as much; the pipe fits its own more closely, and the big circle goes."""
    from slicetrack.detection.misfits import on_surface, reject_shared_support
    from slicetrack.geometry.cylinder_fit import CylinderFit

    rng = np.random.default_rng(29)
    n = 6000
    x, phi = rng.uniform(0, 17, n), rng.uniform(0, 2 * np.pi, n)
    pipe_pts = np.c_[x, 0.25 * np.cos(phi), 3 + 0.25 * np.sin(phi)]
    centre_z = 3 - 0.28                                       # the big circle touches the pipe's top
    near_big = np.abs(np.hypot(pipe_pts[:, 1], pipe_pts[:, 2] - centre_z) - 0.53) < 0.04
    m = 5000                                                  # its other objects, on its circle, noisy
    x2, phi2 = rng.uniform(0, 17, m), rng.uniform(np.pi, 2 * np.pi, m)
    rho2 = 0.53 + rng.normal(0, 0.03, m)
    others = np.c_[x2, rho2 * np.cos(phi2), centre_z + rho2 * np.sin(phi2)]
    xyz = np.concatenate([pipe_pts, others]).astype(np.float32)
    pipe_fit = CylinderFit(True, "", np.array([0, 0, 3.0]), np.array([17, 0, 3.0]), 0.25, np.ones(n, bool), 0.004, n)
    pipe = Recovered((("z", 1),), pipe_fit, np.arange(n), orientation="variant")
    big_idx = np.r_[np.flatnonzero(near_big), n + np.arange(m)]
    big_fit = CylinderFit(True, "", np.array([0, 0, centre_z]), np.array([17, 0, centre_z]), 0.53,
                          np.ones(len(big_idx), bool), 0.03, len(big_idx))
    big = Recovered((("z", 2),), big_fit, big_idx, orientation="variant")
    assert big.fit.n_inliers > pipe.fit.n_inliers
    assert on_surface(big.fit, xyz[pipe.points]).mean() > 0.2 and on_surface(pipe.fit, xyz[big.points]).mean() > 0.2
    kept, refused = reject_shared_support([big, pipe], xyz)
    assert kept == [pipe] and [r.tracks for r in refused] == [big.tracks]
    assert "several objects" in refused[0].reason
    kept, refused = reject_shared_support([big, pipe], xyz, RecoveryParams(shared_support_mutual=False))
    assert kept == [big] and [r.tracks for r in refused] == [pipe.tracks]


def test_a_circle_through_the_corner_of_a_beam_is_refused_and_pipes_seen_over_narrow_arcs_are_not():
    """On the scenes replayed on 2026-12-22, 17 of 38 false detections lay mostly on I-beams: a
    circle passes through the corner where a beam's web meets its flange plate within a pipe's
    noise. Two lines fit such inliers better than the circle; they fit a true arc's worse, by as
    much as the arc is wide, and a narrow arc, where a true pipe would be near the bar, is left."""
    from slicetrack.detection.cylinder_checks import two_face_ratio
    from slicetrack.detection.misfits import reject_two_faces

    rng = np.random.default_rng(3)
    n = 3000
    z, s = rng.uniform(0, 2, n), rng.uniform(0, 0.07, n)
    web = np.c_[np.zeros(n // 2), s[: n // 2], z[: n // 2]]
    plate = np.c_[s[n // 2:], np.zeros(n - n // 2), z[n // 2:]]
    corner = np.concatenate([web, plate]) + rng.normal(0, 0.002, (n, 3))

    def arc(degrees, noise, r=0.1):
        phi = rng.uniform(0, np.radians(degrees), n)
        pts = np.c_[5 + r * np.cos(phi), r * np.sin(phi), rng.uniform(0, 2, n)]
        pts[:, :2] += rng.normal(0, noise * r, (n, 2))
        return pts

    clouds = [corner, arc(120, 0.03), arc(90, 0.10), arc(60, 0.03)]
    starts = [((0.05, 0.05, 0), 0.06)] + [((5, 0, 0), 0.1)] * 3
    recs = []
    for k, (pts, (centre, r)) in enumerate(zip(clouds, starts)):
        fit = fit_cylinder(pts, axis=(0, 0, 1), centre=centre, radius=r)
        assert fit.ok
        recs.append(Recovered((("z", k + 1),), fit, np.arange(len(pts)), orientation="invariant"))
    ratios = [two_face_ratio(r.fit, pts[r.fit.inliers]) for r, pts in zip(recs, clouds)]
    assert ratios[0][0] < 0.8 and ratios[0][1] > 1.3                 # two faces beat the circle
    assert ratios[1][0] > 1.5 and ratios[1][0] < ratios[1][1] * 1.05   # a wide true arc: far above
    assert 1.0 < ratios[3][0] < 1.1 and ratios[3][1] < 1.3            # a narrow one: near 1, left alone
    for k, (r, pts) in enumerate(zip(recs, clouds)):
        xyz = pts.astype(np.float32)
        kept, refused = reject_two_faces([r], xyz)
        assert (len(refused), len(kept)) == ((1, 0) if k == 0 else (0, 1)), (k, ratios[k])
    assert "corner of a beam" in reject_two_faces([recs[0]], corner.astype(np.float32))[1][0].reason
    assert reject_two_faces([recs[0]], corner.astype(np.float32), RecoveryParams(max_two_face_ratio=0))[0] == [recs[0]]


def _tank_with_heads(noise: float, seed: int, *, heads: bool = True):
    """A horizontal tank (r 0.41 m, shell 2.13 m along x at z = 1) with hemispherical heads, seen
    from above one side as the small plant's scanners saw it (seed 21), Gaussian noise of
    ``noise`` radii; the head at one end faces a scanner and is seen ten times as densely.
    Returns ``(points (n, 3), shell length)``."""
    from slicetrack.geometry.sampling import sphere_surface

    rng = np.random.default_rng(seed)
    r, length, zc = 0.41, 2.13, 1.0
    shell = cylinder_surface((0.0, 0.0, zc), (length, 0.0, zc), r, 2500.0, rng)
    parts = [shell[shell[:, 2] > zc - 0.3 * r]]
    if heads:
        for end, out, density in ((0.0, -1.0, 2500.0), (length, 1.0, 25000.0)):
            h = sphere_surface((end, 0.0, zc), r, density, rng)
            parts.append(h[((h[:, 0] - end) * out > 0) & (h[:, 2] > zc - 0.3 * r)])
    p = np.vstack(parts)
    return p + rng.normal(0.0, noise * r, p.shape), length


@pytest.mark.parametrize("noise, seed", [(0.01, 0), (0.01, 1), (0.05, 2), (0.1, 3)])
def test_a_tanks_heads_are_cut_off_its_fit(noise, seed):
    """Small plant 21 at 1 %: a 0.41 m tank's fit ran into its hemispherical heads, whose points
    tilted its axis and doubled its rms. Without the heads (:func:`without_heads`) the fit is level,
    its rms near the noise, its ends within 0.15 m of the shell's, the shell's points kept and the
    heads' beyond the knuckles left out."""
    from slicetrack.detection.track_fit import fit_points, without_heads

    pts, length = _tank_with_heads(noise, seed)
    old = fit_points(np.arange(len(pts)), pts, (("z", 1),), "variant", 0.9, RecoveryParams(), axis=(1, 0, 0),
                     centre=(0.0, 0.0, 1.0), radius=0.41).fit
    assert old.ok and old.length > length + 0.3
    fit, sel = without_heads(old, pts, RecoveryParams())
    assert fit.radius == pytest.approx(0.41, rel=0.02)
    assert angle_deg(fit.axis, (1, 0, 0)) < 0.3
    ends = sorted([fit.p0[0], fit.p1[0]])
    assert abs(ends[0]) < 0.15 and abs(ends[1] - length) < 0.15
    assert fit.rms < max(1.5 * noise, 0.02) * 0.41                        # the noise's, and the knuckles'
    assert noise > 0.02 or fit.rms < 0.6 * old.rms
    assert sel[np.abs(pts[:, 0] - length / 2) < length / 2 - 0.2].all() and not sel[pts[:, 0] > length + 0.2].any()
    assert without_heads(old, pts, RecoveryParams(head_drop=0.0)) is None


def test_a_tank_refused_for_the_rms_of_its_heads_stands_without_them():
    """In the scene-wide rms check (:func:`reject_rms_outliers` with the cloud), the tank's fit with
    its heads is above the bar that five clean pipes set; fitted again without them it stands,
    level. Without the cloud, or with ``head_drop`` 0, it is refused as before."""
    from slicetrack.detection.recovery import reject_rms_outliers
    from slicetrack.detection.track_fit import fit_points

    pts, length = _tank_with_heads(0.01, 8)
    tank = fit_points(np.arange(len(pts)), pts, (("z", 9),), "variant", 0.9, RecoveryParams(), axis=(1, 0, 0),
                      centre=(0.0, 0.0, 1.0), radius=0.41)
    rng = np.random.default_rng(8)
    xyz, pipes = [pts], []
    for k in range(5):
        p = cylinder_surface((5.0 + k, 0.0, 0.0), (5.0 + k, 0.0, 2.0), 0.1, 3000.0, rng)
        p = p + rng.normal(0.0, 0.001, p.shape)
        start = sum(len(x) for x in xyz)
        xyz.append(p)
        pipes.append(fit_points(np.arange(start, start + len(p)), np.vstack(xyz), (("z", k + 1),), "invariant",
                                0.9, RecoveryParams(), axis=(0, 0, 1), centre=(5.0 + k, 0.0, 0.0), radius=0.1))
    xyz = np.vstack(xyz)
    assert tank.ok and all(p.ok for p in pipes)
    off = RecoveryParams(head_drop=0.0)
    for kw, stands in ((dict(xyz=xyz), True), ({}, False), (dict(xyz=xyz, params=off), False)):
        kept, refused = reject_rms_outliers(pipes + [tank], **kw)
        assert len(kept) == 5 + stands and len(refused) == 1 - stands
        if stands:
            (t,) = [r for r in kept if r.tracks == (("z", 9),)]
            assert angle_deg(t.fit.axis, (1, 0, 0)) < 0.3 and t.fit.rms < 0.75 * tank.fit.rms
            assert len(t.points) < len(tank.points)                    # the heads' points left out
        else:
            assert "rms" in refused[0].reason


@pytest.mark.parametrize("noise, seed", [(0.01, 4), (0.05, 5), (0.1, 6)])
def test_a_shell_without_heads_keeps_its_fit(noise, seed):
    """The same tank without heads (a pipe's open ends): nothing is cut, the fit is unchanged."""
    from slicetrack.detection.track_fit import fit_points, without_heads

    pts, length = _tank_with_heads(noise, seed, heads=False)
    idx = np.arange(len(pts))
    rec = fit_points(idx, pts, (("z", 1),), "variant", 0.9, RecoveryParams(head_drop=0.0), axis=(1, 0, 0),
                     centre=(0.0, 0.0, 1.0), radius=0.41)
    assert rec.ok and abs(rec.fit.length - length) < 0.05 + 6 * noise * 0.41    # the ends' noise
    assert without_heads(rec.fit, pts, RecoveryParams()) is None


def test_the_flanges_of_the_fit_before_a_refit_across_the_gaps_still_cut_the_run(monkeypatch):
    """Medium plant 29 at 3 %: the gaps hold the faces of a flange's discs, which drew a 0.25 m
    pipe's refit to 0.272 m and along into the next pipe, and its ring went unseen there; the
    pipes on either side were fused as one. The flanges found on the fit before the refit cut the
    run too: here the refit is made 9 % wider and blind to the flange, and the run (a 0.1 m pipe
    along y seen over 300 degrees, a flange at y = 2) is still cut there; without the flanges of
    the fit before, it is not."""
    import slicetrack.detection.track_fit as track_fit

    rng = np.random.default_rng(29)
    r, zc, yf = 0.1, 1.55, 2.0
    rim = cylinder_surface((0.0, yf - 0.04, zc), (0.0, yf + 0.04, zc), 0.16, 20000.0, rng)
    rho, phi = np.sqrt(rng.uniform(r ** 2, 0.16 ** 2, 3000)), rng.uniform(0, 2 * np.pi, 3000)
    faces = np.c_[rho * np.cos(phi), np.where(np.arange(3000) % 2, yf - 0.04, yf + 0.04), zc + rho * np.sin(phi)]
    xyz, result, track = _pipe_along_y(rng, r, y=(0.5, 3.5), density=6000.0, arc=(-150, 150), noise=0.01,
                                       extra=[rim, faces], zc=zc)
    args = (xyz, np.zeros(3), result.mapping, result.offsets, result.indices)

    def ends(rec):
        return sorted((min(c.p0[1], c.p1[1]), max(c.p0[1], c.p1[1])) for c in rec.cylinders)

    refits = []

    def wider(rec, *a, **k):
        refits.append(replace(rec, fit=replace(rec.fit, radius=1.09 * rec.fit.radius)))
        return refits[-1]

    flanges = track_fit._flanges
    monkeypatch.setattr(track_fit, "_refit_across_gaps", wider)
    monkeypatch.setattr(track_fit, "_flanges", lambda fit, pts, rp: (np.zeros(0) if any(fit is x.fit for x in refits)
                                                                    else flanges(fit, pts, rp)))
    cut = ends(recover_tracks([track], *args))
    assert refits and len(cut) == 2 and cut[0][1] < yf < cut[1][0], cut
    split = track_fit._split
    monkeypatch.setattr(track_fit, "_split", lambda *p, known=None, **k: split(*p, **k))
    assert len(ends(recover_tracks([track], *args))) < 2


def test_a_refit_across_the_gaps_that_confirms_the_slabs_circle_leaves_the_fit_as_it_was():
    """``refit_min_change``: a pipe seen over 300 degrees, whose slabs already give its circle, keeps
    the slabs' fit (medium plant 12 at 0 %: the gaps' points added a rack's supports to a 0.08 m
    pipe refitted at 0.081 m, and its pieces at a flange were refused); with ``refit_min_change``
    0 the new fit is taken."""
    from slicetrack.detection.track_fit import FramePoints, _refit_across_gaps, fit_points, track_points

    r, zc = 0.08, 1.55
    xyz, result, track = _pipe_along_y(np.random.default_rng(12), r, y=(0.5, 3.5), density=6000.0, arc=(-150, 150),
                                       noise=0.01, zc=zc)
    fp = FramePoints(xyz, result.mapping, result.offsets, result.indices, between=between_slices(xyz, result.mapping))
    idx = track_points(track, fp)
    rec = fit_points(idx, xyz, (("z", 1),), "variant", 0.9, RecoveryParams(), axis=(0, 1, 0), centre=(0, 0, zc),
                     radius=r)
    assert rec.ok and rec.fit.radius == pytest.approx(r, rel=0.03)
    assert _refit_across_gaps(rec, idx, track, fp, RecoveryParams()) is rec
    taken = _refit_across_gaps(rec, idx, track, fp, RecoveryParams(refit_min_change=0.0))
    assert taken is not rec and taken.ok and len(taken.points) > len(rec.points)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_axial_radial_is_the_numpy_formula_and_can_leave_the_angles_out(dtype):
    """``axial_radial``'s compiled pass gives the axial positions, distances and angles of the
    plain numpy formula (to rounding), from float32 points as from their float64 copy, and without
    angles when asked."""
    from slicetrack.detection.cylinder_checks import across_frame, axial_radial

    rng = np.random.default_rng(11)
    fit = fit_cylinder(cylinder_surface((0.3, -0.2, 0.1), (1.0, 2.0, 1.5), 0.2, 4000, rng))
    assert fit.ok
    pts = (rng.normal(size=(3000, 3)) + 1).astype(dtype)
    q = pts.astype(np.float64) - fit.p0
    t = q @ fit.axis
    perp = q - t[:, None] * fit.axis
    e1, e2 = across_frame(fit)
    got = axial_radial(pts, fit)
    for g, e in zip(got, (t, np.linalg.norm(perp, axis=1), np.arctan2(perp @ e2, perp @ e1))):
        assert g.dtype == np.float64
        np.testing.assert_allclose(g, e, rtol=0, atol=1e-12)
    same = axial_radial(pts.astype(np.float64), fit)
    for g, s in zip(got, same):
        np.testing.assert_array_equal(g, s)              # float32 in: the same values as its float64 copy
    t2, rho2, ang2 = axial_radial(pts, fit, angles=False)
    np.testing.assert_array_equal(t2, got[0])
    np.testing.assert_array_equal(rho2, got[1])
    assert ang2.shape == (0,)
    empty = axial_radial(np.zeros((0, 3)), fit)
    assert all(len(v) == 0 for v in empty)


@pytest.mark.parametrize("circle", [True, False])
def test_a_variant_tracks_start_read_a_chunk_at_a_time_is_the_whole_copys_bit_for_bit(circle):
    """``_initial`` reads a strip's points in chunks (:mod:`.gathered`): the axis, centre and radius
    of the numpy formulas on the whole float64 copy, bit for bit, over more points than a chunk."""
    from types import SimpleNamespace

    from slicetrack.detection.gathered import CHUNK
    from slicetrack.detection.track_fit import _initial
    from slicetrack.geometry.cylinder_fit import circle_along

    rng = np.random.default_rng(12)
    pipe = cylinder_surface((0.0, 0.0, 1.0), (6.0, 1.0, 1.0), 0.2, 3 * CHUNK, rng)
    xyz = np.r_[rng.uniform(-2, 8, (5000, 3)), pipe].astype(np.float32)
    idx = np.sort(rng.choice(len(xyz), 2 * CHUNK + 777, replace=False)).astype(np.int32)
    mapping = SimpleNamespace(pixel=0.01, u=np.array([1.0, 0, 0]), v=np.array([0, 1.0, 0]), axis=np.array([0, 0, 1.0]))
    track = SimpleNamespace(variant=True, boxes=np.array([[1.0, 1.0, 600.0, 40.0], [1.0, 1.0, 600.0, 38.0]]))
    rp = RecoveryParams(variant_circle_start=circle)
    axis, centre, radius = _initial(track, xyz, idx, mapping, rp)
    # the formulas on the whole copy, as they were
    pts = np.asarray(xyz[idx], dtype=np.float64)
    q = pts - pts.mean(axis=0)
    _, v = np.linalg.eigh(np.cov(np.stack([q @ mapping.u, q @ mapping.v])))
    d2 = v[:, -1]
    expected_axis = d2[0] * mapping.u + d2[1] * mapping.v
    np.testing.assert_array_equal(axis, expected_axis)
    found = circle_along(pts, expected_axis, params=rp.fit) if circle else None
    assert (found is not None) == circle                      # the pipe's circle, seen along its axis
    if found is not None:
        assert found[1] == pytest.approx(0.2, rel=0.05)
        np.testing.assert_array_equal(centre, found[0])
        assert radius == found[1]
    else:
        np.testing.assert_array_equal(centre, pts.mean(axis=0))
        assert radius == pytest.approx(0.2)                   # half the widest box's narrow side
