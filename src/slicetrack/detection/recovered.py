"""What 3D recovery returns, and its options: :class:`RecoveryParams`, :class:`Recovered` (one fit
or failure, with the tracks behind it) and :class:`RecoveryResult` (a sequence's cylinders, labels and
failures). The recovery itself is :mod:`slicetrack.detection.recovery`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slicetrack.errors import ParameterError
from slicetrack.geometry.cylinder_fit import CylinderFit, CylinderFitParams
from slicetrack.geometry.cylinders import Cylinder

__all__ = ["RecoveryParams", "Recovered", "RecoveryResult"]


@dataclass(frozen=True)
class RecoveryParams:
    """Options of the 3D recovery.

    Parameters
    ----------
    margin : int
        Pixels added around each box when gathering its points.
    min_points : int
        Tracks with fewer points are not fitted, and a fit (or a piece cut at a flange) with fewer
        inliers is a failure (at 5 % noise a 0.4 m piece of clutter was kept on 13 inliers of its
        39 points; the fewest a true cylinder of medium plant 12 had was 181).
    min_radius : float
        A fit of a smaller radius, m, is refused: a line of points, thinner than any pipe a slice's
        pixels show (on the large plant of seed 12 at 1 %, a part of a strip track whose box stayed
        6 x 484 px over its 10 frames, cut in two when the track failed, was fitted at r 0.005 m on
        42 inliers over 4.7 m; the synthesiser's thinnest pipe is 0.02 m, and no fit on the ten
        medium benchmark scenes is under 0.0199 m).
    max_radius : float
        Fits with a larger radius are failures, m.
    min_length_over_radius : float
        A fitted cylinder shorter than this many radii is a failure (a sphere's cap, a blob).
    min_length : float
        A fitted cylinder shorter than this is a failure, m (3 slices of the default interval:
        shorter runs are mostly caps, fittings, pieces of equipment and the stubs of pipes beside a
        flange or a tee; at 5 % noise, 0.3 rather than 0.25 took the false detections of medium
        seeds 12 and 777 from 3 to 0 and from 7 to 6 without losing a cylinder).
    max_rms_fraction : float
        A fit whose inlier RMS exceeds this fraction of its radius (plus 5 mm) is a failure.
    max_radius_change : float
        A fit whose distance from the axis changes along it by more than this fraction of its radius
        (plus 2 mm) between its middle and end thirds is a failure (spheres, cones, reducers).
    radius_change_band : float
        That distance is the median over the points within this many radii of the surface
        (:func:`.radius_change`). 0.25 (it was 0.5): a sphere's band departs from the cylinder that
        fits it best by about 0.15 radii, while a flange, an elbow or a support 0.25-0.5 radii off a
        pipe's surface moved a third's median (medium plant 12 at 5 % noise: a 0.56 m pipe of r 0.2 m
        above a flange stood only with the narrower band). Over the benchmark's ten medium scenes,
        0.25 found 2 strict cylinders and 3 in all more than 0.5 (0.3: 2 and 2), with the same false
        detections; 0.2 let a false one through on plant 26.
    min_arc_deg, min_flatness : float
        A fit whose inliers cover less than this arc around the axis and that a plane fits nearly
        as well (plane rms under ``min_flatness`` times the cylinder's) is a flat patch (a platform
        or a beam in a strip), not a cylinder.
    max_flat_any_arc : float
        Whatever the arc, a fit that a plane fits about as well (plane rms under this times the
        cylinder's) is not a cylinder: the curvature is not in its points (at 5 % noise a 1.07 m
        circle through the arcs of two rack pipes 0.41 m apart covered 220 degrees at a ratio of
        1.0; the true cylinders of medium plant 12 are at 4.5 or more at 5 %, 2.9 at 10 %).
    narrow_arc_round : float
        A fit of a narrow arc that a plane fits less well than ``min_flatness`` times (but at least
        ``max_flat_any_arc`` times) stands when its surface is round with a margin: its departure
        from the circle (:func:`.out_of_round`) is at most this share of the roundness bar (0: never).
        The flatness ratio falls with the noise: a horizontal pipe seen from one side in z slices is
        an arc of 80-140 degrees, and at 3 % noise medium plant 777's pipes of 0.2 and 0.3 m came at
        ratios of 3.1 and 1.5-5 (sector medians 0.02-0.09 of the bar), while a circle through an
        I-beam's flange and the pipe on it came at 2.1 and 0.82 of the bar.
    max_radius_over_box : float
        A track's cylinder may not be wider than its boxes: its radius is at most this times half
        the largest narrow side of its boxes (plus two pixels); wider fits span several objects.
        A variant track's boxes are chords of its pipe's side, narrow where the slices cut the
        wall steeply, so with ``variant_span``, for a fit whose axis lies across the slices (over 70
        degrees off the slicing axis), the frames it was seen in (Online ones: a bridged frame's box
        is a guess), times the interval, count as a side too: at 3 % noise the strips of
        a horizontal tank of r 0.9 m seen from one side were 0.25 m across at most, over 14 frames,
        while circles through a rack's I-beam and the pipes on it (r 0.27-0.29 m, boxes of 0.34 m
        at most) had 2-3 Online frames of 5-6.
    variant_span : bool
        See ``max_radius_over_box``.
    variant_circle_start : bool
        Start a variant track's fit from the circle its points make seen along the strip (the
        cross-section the slices sample one chord at a time), not from a radius of half its widest
        box at the points' centroid; the old start when that circle is degenerate.
    rms_outlier_factor : float
        Fits whose rms / radius exceeds this times the median over the scene's fits (plus 0.5 mm) are
        refused (0: off); see :func:`.reject_rms_outliers`. 2 again since the floor below: 2 had
        refused clean fits of 0.25 m rack pipes at 0 % noise, whose bands held 5 mm of clutter (0.02
        radii, the scene's median 0.007), which the floor now keeps, and 3 let through thin box
        edges at 10 % noise (0.15-0.17 radii, the scene's median 0.054). On medium plant 12 at 0-10 %
        noise no true cylinder's fit came above 0.86 of the bar at 2.
    rms_outlier_floor : float
        The bar of :func:`.reject_rms_outliers` is never under this many radii. In a noise-free
        scan the median is a millimetre or two, and 3 times it refused pipes whose inlier bands hold
        a few millimetres of a tee's, a flange's or a support's points: at 0 % noise medium plant 12
        lost four true cylinders at 0.016-0.029 radii, while the misfits the rule is for (a circle
        through three rack pipes, a pipe's cap) were at 0.036 and 0.040.
    max_out_of_round, out_of_round_noise : float
        A fit whose surface departs from its circle (:func:`.out_of_round`) by more than
        ``max_out_of_round`` radii plus ``out_of_round_noise`` times the noise is refused: a box, an
        I-beam, two objects. The noise term keeps noisy scans' true pipes (whose fits bend towards the
        scatter: 0.3 of the noise at 10 %) from the bar; see :func:`.reject_out_of_round`.
    end_trims : tuple of float
        A fit out of round is fitted again without this much of one end (m, the shortest first:
        a run that went on into an elbow's first slices) and kept when that fit is round; empty:
        never.
    max_interior_share : float
        A fit with more points deep inside its circle than this share of its inliers is refused
        (:func:`.reject_filled`; 0: off).
    max_two_face_ratio : float
        A fit whose inliers two straight faces explain within this many times its circle's rms is
        refused as the corner of a beam (:func:`.reject_two_faces`; 0: off), when a true arc as
        wide, of its radius and noise, would give ``two_face_true_arc`` or more.
    coaxial_duplicates : bool
        Of two fits on one axis that overlap along it, the one with fewer inliers is refused
        (:func:`.reject_coaxial_duplicates`).
    max_shared_support : float
        A fit with more than this share of its inliers on the surface of a fit with more inliers
        is refused (:func:`.reject_shared_support`; 0: off).
    shared_support_mutual : bool
        Unless the other fit's inliers lie on its surface by as much, and it fits its own inliers
        more closely (rms over radius): then the other, a circle through several objects, is
        refused instead (medium plant 29 at 3 %: a 17 m fit of r 0.53 m through a 0.25 m rack pipe,
        its neighbour and the beams under them refused the pipe's own fit).
    fuse : bool
        Fuse fragments of one cylinder.
    max_gap : float
        Largest gap along the axis between two fragments that are fused, m (a rack pipe hides behind
        others for metres: on medium plants, pieces of one 17 m pipe were found 6.2 m apart, their
        axes within a millimetre of each other's).
    split_at_flanges : bool
        Cut a run where a wider ring surrounds it (a flange: the truth's cylinders end there).
    flanges_between_slabs : bool
        Look for flanges among the points between the slabs too (those of the recovery's
        ``FramePoints.between``), for runs within 30 degrees of the slicing axis: a flange 4 cm long
        can lie almost wholly in a 3 cm gap.
    flanges_across_gaps : bool
        For runs more than 60 degrees from the slicing axis, look for flanges among the points of
        the gaps beside the track's frames too, inside its boxes there (those of the frames on
        either side): the slabs cut such a pipe along its length, and they hold the pipe's surface
        and its flange's wider ring at different angles around the axis, so the ring seemed to lie
        where the pipe was not seen (medium plant 27: a rack pipe's flange in 5 of 12 sectors, the
        pipe in 9).
    flanges_around_across : bool
        For runs more than 60 degrees from the slicing axis, look for flanges among every point of
        the slabs and gaps within 2.2 radii + 2 cm of the axis, not only those in the track's boxes
        (grown by their size): a level pipe's track follows its strip in a slab or two, where a
        flange's rim is two short arcs on either side (medium plant 31 at 3 %: the flange between
        two 0.2 m pipes on one line lay in 2 of 12 sectors among each track's points, in 6 among
        all the points around the axis, and the two pipes were fitted as one 13 m run).
    flange_must_end : bool
        A ring counts as a flange only where it ends along the axis as a flange does (at most half
        a radius long, :func:`.flange_breaks`): two parallel rack pipes either side of a pipe, as
        far from it on both sides, made a ring too (medium plant 27: a 17 m pipe cut at 11 m).
    flange_thickness : bool
        A ring counts as a flange only when its points spread along the axis more than the fit's
        noise (:func:`.flange_breaks`' ``surface_rms``): the face of a column beside a rack pipe is
        a plane across its axis (medium plant 28: a 14 m pipe cut at both of its rack's columns).
    flange_not_flat : bool
        A ring whose points lie closer to a line across the axis than to their circle is a flat
        face or a beam's edges, not a flange (:func:`.flange_breaks`' ``not_flat``; medium plant 27:
        the I-beam a 4 cm rack pipe rests on cut it 0.7 m from its end).
    flange_not_collar : bool
        A ring with fewer points than its bin holds between the pipe's surface and 1.25 radii is a
        tee's collar, not a flange (:func:`.flange_breaks`' ``not_collar``), when a run is first cut.
        Off: on the 13 replayed scenes of 2026-12-22 it kept two runs from being cut where they
        went on through an elbow (plants 27 and 31), cuts that matched their pipes, and each run
        came out past its pipe's end as a false detection. The check of ``flanges_at_piece_radius``
        applies it.
    flanges_at_piece_radius : bool
        When the pieces a run is cut into come out wider or narrower than the run (by over 3 %),
        its rings are measured again from the pieces' radius with the collar rule
        (``flange_not_collar``), and a cut at a ring that is then no flange is undone (medium plant
        28 at 3 %: a 0.125 m pipe fitted at 0.114 m through the elbow at its end, where its tee's
        collar stood at 1.25 of that radius, was cut there; its pieces came out at 0.125 m).
    min_piece : float
        Shortest piece a cut leaves, m.
    max_flange_pipe_radius : float
        Only runs of a smaller radius are cut at flanges (pipes; a vessel's nozzles are not flanges).
        0.33 m: a 0.3 m pipe's fit comes out a little wider or narrower (medium plant 26 at 3 %
        noise: two 45-degree pipes of 0.3 m on one line, fitted as one run of 0.302 m, were not cut
        at their flange under a bar of 0.3 m; 0.33 m and 0.45 m give the ten benchmark scenes the
        same cylinders but that one).
    one_object : bool
        Fit again on one pipe a circle that passes through the arcs of two pipes side by side (see
        :func:`._one_object`).
    min_cluster_share : float
        The second arc holds at least this share of the fit's inliers.
    max_part_radius : float
        The larger arc's own circle is at most this times the fit's radius (0.9; it was 0.85 until
        variant fits started from their cross-section's circle, whose fit through two rack pipes'
        arcs came nearer the larger pipe's radius: 0.288 m over pipes of 0.25 and 0.2 m, 0.3 m from
        the old start; on the benchmark's seven scenes 0.85 and 0.9 give the same cylinders). 1.5
        since the second session of 2026-12-22: a circle through a pipe's arc and a thin neighbour's
        is about as wide as the pipe, and a short arc's own circle is loosely fixed (medium plant 27
        at 3 %: a fit of r 0.219 m through a 0.2 m rack pipe and a 0.03 m one, whose larger arc's own
        circle was 0.256 m; the pipe was missed). On the ten replayed scenes 1.5 finds it and changes
        nothing else.
    min_end_share : float
        A track's first and last frames are left out, and the run fitted again, while under this
        share of their points are the fit's inliers (0: off): a track born on a tee or a flange
        and bridged to the pipe by association, or one that ran past the pipe's end, brings another
        object's points at its ends (medium plant 12's pipe 56, r 0.2 m, was refused for the rms
        of five bridged frames below it). Invariant tracks only: a variant track's frames cross
        its pipe, its ends are not at its first and last slices.
    other_side_points : int
        Points the fit started on the other side of an arc is tried on first (see
        :func:`._other_side`).
    join_strips : bool
        Fit again, as one track, variant tracks of one pipe some of which failed alone (see
        :func:`.join_failed_strips`).
    join_gap, join_cover, join_reach : int, float, float
        Two variant tracks are of one pipe when their boxes, grown by ``join_reach`` pixels, overlap
        by ``join_cover`` of the smaller in a frame both are in, or where one ends and the other
        begins at most ``join_gap`` frames later (strips a few pixels thin, a few pixels apart:
        3 % noise, medium plant 777, a 0.3 m pipe's tracks overlapped by 0.33 ungrown).
    stray_share, stray_gap : float, float
        A group of a fit's inliers at an end of it, cut from the rest by ``stray_gap`` m along the
        axis (or two radii, when more) without one and holding under ``stray_share`` of them, is
        left out of the fit and its ends (``stray_share`` 0: off; see :func:`.without_stray_ends`).
    split_strips : bool
        A variant track that still fails (after the joins) is cut in two where its boxes change
        most from one frame to the next, and each part fitted on its own (see
        :func:`.split_failed_strips`).
    extend_share, extend_gap : float, int
        A run along the slicing axis is followed past its track's first and last frames, a frame at
        a time, through frames holding on the fitted surface at least ``extend_share`` of the
        inliers a track frame holds (median) around half as many sectors, over at most
        ``extend_gap`` frames without, and up to a frame with as many points off the surface as on
        it within a flange's reach, around it (``extend_share`` 0: off); see :func:`.extend_run`.
        ``extend_gap`` 7 (it was 5): on the small plant of seed 21 a 4 cm pipe hidden for 0.5 m
        behind another and seen sparsely beyond (5-9 points a slice) was found as its lower
        quarter; over the thirteen medium scenes 7 found one strict cylinder more (plant 28) and
        lost none.
    extend_short : bool
        A run at least ``min_length`` long that fails only for being shorter than
        ``min_length_over_radius`` radii (a vessel or a wide pipe the proposals lost after a few
        slices) is followed as a longer run is (:func:`.extend_run`), and stands when the longer fit
        passes every test (medium plant 30 at 3 %: a vessel of r 1.96 m). Runs shorter than
        ``min_length`` are not: followed, the short runs of thin pipes mostly grew into pieces of
        pipes that their slices hardly hold (three false detections more on plant 29).
    refit_across_gaps : float
        A variant track's standing fit lying across the slices (more than 60 degrees from the
        slicing axis) is fitted again on its points and the points between the slabs in its boxes
        within this many radii (plus 2 cm) of its axis, then once more with the gaps' points
        gathered the same way around the new axis, and the last fit is kept when it stands (0:
        off). The slabs cut such a pipe along its length in two or three bands of its arc, through
        which a narrower circle passes nearly as well; the gaps hold the rest of the arc the
        scanner saw (medium plant 777 at 10 %: a 0.1 m rack pipe fitted at 0.045 m and two 0.065 m
        pipes at 0.043 m are found). Over thirteen replayed scenes: two more cylinders found, two
        false detections fewer, no scene worse. Keeping only the gaps' points on the first new
        fit's surface let circles through racks pass the shape checks (three more false
        detections); reaching 2 radii drew fits to neighbours and supports.
    refit_keep_inliers : float
        The new fit of ``refit_across_gaps`` is kept only when this share of the old fit's inliers
        are inliers of it too: the same surface better seen, not another one the gaps' points drew
        the fit to (at 0.9 a rack pipe's better fit was refused and a circle through its rack
        stood in its place).
    refit_min_change : float
        The new fit is kept only when its radius differs from the old fit's by more than this share
        of it: the refit corrects circles too narrow for their pipe (17-55 % on medium plant 777),
        and where the gaps' points confirm the old circle they only add what lies around the pipe.
    refit_max_growth : float
        Nor is it kept when its radius is more than this many times the old one: the narrow circles the
        refit corrects were 0.45-0.66 of their pipe's radius (2.2 and 1.5 times), while a 0.04 m
        rack pipe (medium plant 12 at 0 %) was refitted as a 0.285 m circle through its rack (7
        times), then refused as wider than its frames, and the pipe was lost.
    head_drop : float
        A fit refused as far noisier than the scene is fitted again without its ends where its
        surface curves in towards the axis by more than this many radii (and three standard errors
        of the noise) within a radius of an end, a vessel's or a tank's heads, and kept when that
        fit stands (see :func:`.reject_rms_outliers`; 0: off).
    fit : CylinderFitParams
    """

    margin: int = 1
    min_points: int = 30
    min_radius: float = 0.01
    max_radius: float = 3.0
    min_length_over_radius: float = 1.0
    min_length: float = 0.3
    max_rms_fraction: float = 0.25
    max_radius_change: float = 0.04
    radius_change_band: float = 0.25
    min_arc_deg: float = 150.0
    min_flatness: float = 6.0
    max_flat_any_arc: float = 2.0
    narrow_arc_round: float = 0.5
    max_radius_over_box: float = 1.5
    variant_span: bool = True
    variant_circle_start: bool = True
    rms_outlier_factor: float = 2.0
    rms_outlier_floor: float = 0.03
    max_out_of_round: float = 0.025
    out_of_round_noise: float = 0.15
    end_trims: tuple[float, ...] = (0.1, 0.2, 0.3)
    max_interior_share: float = 0.08
    max_two_face_ratio: float = 1.05
    two_face_true_arc: float = 1.3
    coaxial_duplicates: bool = True
    max_shared_support: float = 0.2
    shared_support_mutual: bool = True
    fuse: bool = True
    max_gap: float = 8.0
    split_at_flanges: bool = True
    flanges_between_slabs: bool = True
    flanges_across_gaps: bool = True
    flanges_around_across: bool = True
    flange_must_end: bool = True
    flange_thickness: bool = True
    flange_not_flat: bool = True
    flange_not_collar: bool = False
    flanges_at_piece_radius: bool = True
    min_piece: float = 0.1
    max_flange_pipe_radius: float = 0.33
    one_object: bool = True
    min_cluster_share: float = 0.1
    max_part_radius: float = 1.5
    min_end_share: float = 0.3
    extend_share: float = 0.3
    extend_gap: int = 7
    extend_short: bool = True
    other_side_points: int = 2000
    join_strips: bool = True
    join_gap: int = 2
    join_cover: float = 0.5
    join_reach: float = 3.0
    split_strips: bool = True
    stray_share: float = 0.05
    stray_gap: float = 0.5
    refit_across_gaps: float = 1.3
    refit_keep_inliers: float = 0.8
    refit_min_change: float = 0.05
    refit_max_growth: float = 3.0
    head_drop: float = 0.03
    fit: CylinderFitParams = field(default_factory=CylinderFitParams)

    def __post_init__(self) -> None:
        if (self.margin < 0 or self.min_points < 3 or not 0 <= self.min_radius < self.max_radius
                or self.max_gap < 0):
            raise ParameterError("margin >= 0, min_points >= 3, 0 <= min_radius < max_radius and max_gap >= 0 are "
                                 "required")
        if self.other_side_points < 50:
            raise ParameterError(f"other_side_points >= 50 is required (got {self.other_side_points})")
        if self.join_gap < 0 or not 0 < self.join_cover <= 1 or self.join_reach < 0:
            raise ParameterError(f"join_gap >= 0, 0 < join_cover <= 1 and join_reach >= 0 are required (got "
                                 f"{self.join_gap}, {self.join_cover}, {self.join_reach})")
        if self.narrow_arc_round < 0 or not self.radius_change_band > 0:
            raise ParameterError(f"narrow_arc_round >= 0 and radius_change_band > 0 are required (got "
                                 f"{self.narrow_arc_round}, {self.radius_change_band})")
        if not 0 <= self.stray_share < 0.5 or not self.stray_gap > 0:
            raise ParameterError(f"0 <= stray_share < 0.5 and stray_gap > 0 are required (got {self.stray_share}, "
                                 f"{self.stray_gap})")
        if (self.refit_across_gaps < 0 or not 0 <= self.refit_keep_inliers <= 1 or self.refit_min_change < 0
                or self.refit_max_growth < 1):
            raise ParameterError(f"refit_across_gaps >= 0, 0 <= refit_keep_inliers <= 1, refit_min_change >= 0 and "
                                 f"refit_max_growth >= 1 are required (got {self.refit_across_gaps}, "
                                 f"{self.refit_keep_inliers}, {self.refit_min_change}, {self.refit_max_growth})")
        if not 0 <= self.head_drop < 1:
            raise ParameterError(f"0 <= head_drop < 1 is required (got {self.head_drop})")
        if self.max_two_face_ratio < 0 or self.two_face_true_arc < 1:
            raise ParameterError(f"max_two_face_ratio >= 0 and two_face_true_arc >= 1 are required (got "
                                 f"{self.max_two_face_ratio}, {self.two_face_true_arc})")


@dataclass(frozen=True, eq=False)
class Recovered:
    """The outcome for one track (or a fused group of tracks).

    Attributes
    ----------
    tracks : tuple of (str, int)
        ``(sequence, track id)`` of the tracks behind it.
    fit : CylinderFit or None
    points : (n,) int32 or int64
        Indices into the cloud of the points the fit saw (its inliers are ``points[fit.inliers]``);
        int32 when every index fits, as in the slices' own index (a large plant's fits hold tens of
        millions of points, kept to the end of the detection).
    reason : str
        Why there is no cylinder ("" when there is one).
    orientation : str
    score : float
        Mean proposal score of its boxes.
    breaks : (k, 3) float64
        Positions on the axis where a wider ring (a flange) surrounds the run, inside it (where it
        was cut) or at an end: fragments are not fused across them.
    """

    tracks: tuple[tuple[str, int], ...]
    fit: CylinderFit | None
    points: np.ndarray
    reason: str = ""
    orientation: str = ""
    score: float = 0.0
    breaks: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def __post_init__(self) -> None:
        p = np.asarray(self.points)
        if p.dtype.itemsize > 4 and np.issubdtype(p.dtype, np.integer) and (not len(p) or p.max() < 2**31):
            object.__setattr__(self, "points", p.astype(np.int32))

    @property
    def ok(self) -> bool:
        return not self.reason

    @property
    def sequence(self) -> str:
        return self.tracks[0][0] if self.tracks else ""


@dataclass(frozen=True, eq=False)
class RecoveryResult:
    """Cylinders of a sequence and the cloud's per-point labels.

    Attributes
    ----------
    cylinders : list of Cylinder
        In the cloud's own (input) coordinates; ids 1..n.
    cylinder_of_track : dict of int to int
        Track id -> cylinder id.
    labels : (N,) int32
        Per cloud point: the id of the cylinder whose inlier it is, 0 for none.
    failures : list of Recovered
        Tracks without a cylinder, with their reasons.
    """

    cylinders: list[Cylinder]
    cylinder_of_track: dict[int, int]
    labels: np.ndarray
    failures: list[Recovered]
