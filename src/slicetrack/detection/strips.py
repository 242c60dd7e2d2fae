"""Strip proposals: the open strips a pipe near parallel to the slices leaves, found as lines.

A variant ingredient (5.2.3) is a strip metres long and a few centimetres wide: the two side lines
of a pipe cut through its middle, one filled band where the slice grazes its top, or one line where
the scanner saw one side only. Scanning windows place such boxes poorly (aspect 1:100 and more, and
broken by occlusion into pieces along their length), so this stage finds them as lines instead:

1. **Lines per direction.** The occupied pixels are rotated into each of a few directions (0, 45,
   90 and 135 degrees); there, the count of occupied pixels in a box elongated along the direction
   bridges sparse sampling and small gaps, and an opening with a line ``min_length`` long keeps only
   runs that long. Each connected run is a *fragment*; its box is the extent of the original
   occupied pixels it holds, without the sparse rows at its sides (stray points beside a thin strip
   would otherwise widen its box past IoU 0.5).
2. **Chains.** Collinear fragments (overlapping across the direction) separated along it by at most
   a gap are joined; several gaps are tried (0, 1.5 m, 6 m), since a support or a shadow breaks a
   rack pipe's line where a flange would too, and which is which is the classifier's call.
3. **Pairs.** Each chain is paired with the next one across (within twice the largest radius) that
   overlaps it along for half the shorter's length: the two side lines of one pipe.

Every fragment, chain and pair with aspect at least ``min_aspect`` along its direction is a
candidate; boosted trees on its shape (kind, chain gap, direction, fragments, length, width, fill,
pair gap and balance, grey level) and on what lies around its box (the cascade's context features)
give its probability. Candidates are about a hundred per slice, not the hundreds of thousands of
windows the cascade places.

A piece of a pipe's strip looks like the whole strip, and a strip that joins two pipes looks like
either: whether a candidate is the ingredient depends on the candidates around it. So a second set
of trees (stacking, as in auto-context) reads each candidate's features again with what the first
probabilities of the others say of it (:func:`strip_relations`: the best probability of a larger
candidate holding it, of a smaller one it holds, of a near duplicate, ...), and gives the
proposal's score. It is trained on first probabilities the first trees gave on sequences they were
not fitted on (:mod:`slicetrack.trainer.strips`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse.csgraph import connected_components

from slicetrack.detection.context import context_features, n_context
from slicetrack.detection.trees import BoostedTrees
from slicetrack.errors import ParameterError
from slicetrack.geometry.boxes import intersection_matrix, iou_matrix

__all__ = ["StripParams", "strip_candidates", "strip_features", "strip_rows", "strip_relations", "StripStage",
           "N_SHAPE", "N_FEATURES", "N_RELATIONS"]

#: shortest line crossing a fragment that splits it, m
MIN_CROSSING = 0.05

#: a flange's collar beside a strip: the band looked at beyond the fragment's own, m (from, to),
#: and its longest extent along the fragment, m (synthetic flanges stand 0.025 m or more proud of
#: their pipe and are max(0.04, r / 2) long)
FLANGE_BESIDE = (0.02, 0.07)
FLANGE_LONGEST = 0.12

#: shape features per candidate (see :func:`strip_candidates`)
N_SHAPE = 10


@dataclass(frozen=True)
class StripParams:
    """How strips are looked for, in metres (converted with the slices' pixel size).

    Parameters
    ----------
    directions : tuple of float
        Line directions, degrees from the image's x axis.
    across : int
        Width in pixels of the counting box across the direction.
    along : float
        Length of the counting box along the direction, m (bridges sparse sampling).
    min_count : int
        Occupied pixels in the counting box for its centre to be on a line.
    min_length : float
        Shortest fragment, m (the opening's line; also the shortest candidate).
    chain_gaps : tuple of float
        Gaps along a line, m, up to which collinear fragments are joined (0: fragments alone).
    max_pair_gap : float
        Largest gap between the two side lines of one pipe, m (twice the largest radius looked for).
    min_aspect : float
        Length over width along the direction of a candidate.
    trim : float
        A fragment's rows across the direction holding fewer than this share of its fullest row's
        pixels (and fewer than 2) are left out of its box.
    split_rows : int
        A fragment's rows further apart than this across the direction (after trimming) are split
        into fragments (0: never).
    split_at_crossings : bool
        Also propose the pieces of each fragment between the perpendicular lines that cross it (a
        support, a tee's branch: where one pipe run ends and the next begins).
    split_at_flanges : bool
        Also propose the pieces of each fragment between the flange collars along it: short runs
        of pixels standing out of its band on a side (see :func:`_flange_pieces`), and pair a
        piece with the other side line's piece. Off by default and in the shipped model until a
        strip stage trained with it ships (files without the key read as off).
    split_at_bends : bool
        Also propose each fragment without its bent ends (see :func:`_bent_end_pieces`): where a
        pipe turns through an elbow, the elbow's cut curves out of the strip's band, and the
        fragment, which holds it, runs past the pipe's end. Off in files without the key.
    """

    directions: tuple[float, ...] = (0.0, 90.0, 45.0, 135.0)
    across: int = 5
    along: float = 0.41
    min_count: int = 2
    min_length: float = 0.3
    chain_gaps: tuple[float, ...] = (0.0, 1.5, 6.0)
    max_pair_gap: float = 2.0
    min_aspect: float = 2.5
    trim: float = 0.1
    split_rows: int = 3
    split_at_crossings: bool = True
    split_at_flanges: bool = False
    split_at_bends: bool = False

    def __post_init__(self) -> None:
        if not self.directions or self.across < 1 or self.along <= 0 or self.min_count < 1 \
                or self.min_length <= 0 or self.max_pair_gap < 0 or self.min_aspect < 1 or not 0 <= self.trim < 1:
            raise ParameterError("strip parameters: directions needed, across >= 1, along > 0, min_count >= 1, "
                                 "min_length > 0, max_pair_gap >= 0, min_aspect >= 1, 0 <= trim < 1")
        if any(g < 0 for g in self.chain_gaps) or not self.chain_gaps:
            raise ParameterError("strip chain gaps must be >= 0 (0: fragments alone)")

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}

    @classmethod
    def from_json(cls, doc: dict) -> "StripParams":
        doc = {"split_at_flanges": False, "split_at_bends": False, **doc}   # files from before the options
        return cls(**{k: (tuple(float(x) for x in v) if isinstance(v, list) else v) for k, v in doc.items()})


def _frame_matrix(degrees: float) -> np.ndarray:
    """(2, 2) map of image x, y to along, across of a direction: a rotation, or for 0 and 90
    degrees the identity and the swap of rows and columns (exact on pixels)."""
    if degrees % 180 == 0:
        return np.eye(2)
    if degrees % 180 == 90:
        return np.array([[0.0, 1.0], [1.0, 0.0]])
    c, s = np.cos(np.radians(degrees)), np.sin(np.radians(degrees))
    return np.array([[c, s], [-s, c]])


def _rotated(points: np.ndarray, degrees: float) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, int, int]]:
    """(n,) int32 along and across coordinates (from 0) of pixels ``points`` (n, 2) rows, cols,
    and the frame they are in (its matrix and offsets, for :func:`_to_frame`)."""
    m = _frame_matrix(degrees)
    uv = np.rint(np.stack([points[:, 1], points[:, 0]], axis=1) @ m.T).astype(np.int32)
    u0, v0 = int(uv[:, 0].min()), int(uv[:, 1].min())
    return uv[:, 0] - u0, uv[:, 1] - v0, (m, u0, v0)


def _to_frame(x: np.ndarray, y: np.ndarray, frame) -> tuple[np.ndarray, np.ndarray]:
    """Image coordinates (float) into a direction's along / across coordinates (unrounded)."""
    m, u0, v0 = frame
    return m[0, 0] * x + m[0, 1] * y - u0, m[1, 0] * x + m[1, 1] * y - v0


def _from_frame(u: np.ndarray, v: np.ndarray, frame) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`_to_frame`: image x, y."""
    m, u0, v0 = frame
    inv = np.linalg.inv(m)
    return inv[0, 0] * (u + u0) + inv[0, 1] * (v + v0), inv[1, 0] * (u + u0) + inv[1, 1] * (v + v0)


def _group(label, pts, u, v):
    """Boxes (k, 4) x0, y0, x1, y1 and extents (k, 4) along0, along1, across0, across1 of pixels
    grouped by ``label``."""
    if not len(label):
        return np.zeros((0, 4)), np.zeros((0, 4))
    step = np.diff(label)
    if (step < 0).any():             # a fragment's pixels come sorted by label (no copies then)
        order = np.argsort(label, kind="stable")
        label, pts, u, v = label[order], pts[order], u[order], v[order]
        step = np.diff(label)
    starts = np.flatnonzero(np.r_[True, step != 0])
    del step
    lo, hi = np.minimum.reduceat, np.maximum.reduceat
    boxes = np.stack([lo(pts[:, 1], starts), lo(pts[:, 0], starts), hi(pts[:, 1], starts), hi(pts[:, 0], starts)], 1)
    ext = np.stack([lo(u, starts), hi(u, starts), lo(v, starts), hi(v, starts)], 1)
    return boxes.astype(float), ext.astype(float)


def _fragments(points: np.ndarray, degrees: float, p: StripParams, pixel: float):
    """The line fragments in one direction: boxes (k, 4) x0, y0, x1, y1 (inclusive, image pixels),
    extents (k, 4) along0, along1, across0, across1 (rotated pixels), the pixels behind them
    (fragment index, rows / cols, along, across) with the frame, for :func:`_pieces`, and the
    occupied pixels in that frame (rows across, columns along)."""
    u, v, frame = _rotated(points, degrees)
    # a byte a pixel of the rotated frame (a 45-degree frame of a 3400 x 2600 px slice is 4300 px
    # square), each image let go once read: the counts are exact integers in 16 bits
    mask = np.zeros((int(v.max()) + 1, int(u.max()) + 1), np.uint8)
    mask[v, u] = 1
    along = max(1, int(round(p.along / pixel)) | 1)
    depth = cv2.CV_16U if along * p.across < 1 << 16 else cv2.CV_32S
    count = cv2.boxFilter(mask, depth, (along, p.across), normalize=False, borderType=cv2.BORDER_CONSTANT)
    line = (count >= p.min_count - 0.5).astype(np.uint8)
    del count
    if not p.split_at_flanges:          # the collars read the mask; nothing else does
        mask = None
    length = max(2, int(round(p.min_length / pixel)))
    line = cv2.morphologyEx(line, cv2.MORPH_OPEN, np.ones((1, length), np.uint8))
    k, lab = cv2.connectedComponents(line, connectivity=8)
    del line
    label = lab[v, u] - 1
    del lab
    on = label >= 0
    label, pts, u, v = label[on], points[on], u[on], v[on]
    if len(label) and p.trim > 0:      # leave out the sparse rows at a fragment's sides
        rows = int(v.max()) + 1
        key = label.astype(np.int64) * rows + v
        per_row = np.bincount(key, minlength=(k - 1) * rows)
        full = np.zeros(k - 1, np.int64)
        np.maximum.at(full, label, per_row[key])
        n_row = per_row[key]
        keep = (n_row >= np.maximum(2, p.trim * full[label])) | (n_row == full[label])
        label, pts, u, v = label[keep], pts[keep], u[keep], v[keep]
    if len(label) and p.split_rows:
        # rows left apart by an empty (or trimmed) row are two fragments: neighbouring pipes of a
        # rack, which the counting box joins, and the two side lines of one pipe (paired again below)
        order = np.lexsort((v, label))
        label, pts, u, v = label[order], pts[order], u[order], v[order]
        new = np.r_[True, (np.diff(label) != 0) | (np.diff(v) > p.split_rows)]
        label = np.cumsum(new, dtype=np.int32) - 1
        k = int(label[-1]) + 2
    # fragments numbered 0..k-1 in label order, as _group lists them
    if len(label):
        present = np.zeros(k, bool)
        present[label] = True
        label = (np.cumsum(present, dtype=np.int32) - 1)[label]
    boxes, ext = _group(label, pts, u, v)
    return boxes, ext, (label, pts, u, v, frame), mask


def _pieces(ext: np.ndarray, pixels, cross_ext: np.ndarray, cross_frame, p: StripParams, pixel: float):
    """The pieces of each fragment between the perpendicular fragments that cross it (a support, a
    tee's branch): boxes and extents as :func:`_fragments` gives, those at least ``min_length`` long.

    A crossing runs through the fragment's band and out of it on at least one side (a support, a
    tee's branch, a large flange's collar); the pixels under it belong to neither piece. A small
    flange's collar is no line of its own (it is trimmed away as a sparse row of whatever line
    holds it), so it does not split.
    """
    label, pts, u, v, frame = pixels
    # the counting box smears a stray point beside a line into a crossing: 5 cm of its own at least
    cross_ext = cross_ext[cross_ext[:, 1] - cross_ext[:, 0] + 1 >= MIN_CROSSING / pixel]
    if not len(ext) or not len(cross_ext):
        return np.zeros((0, 4)), np.zeros((0, 4))
    # each crossing's centre line (its own along axis, mid-across) in this direction's frame
    mid = (cross_ext[:, 2] + cross_ext[:, 3]) / 2
    xs, ys = _from_frame(np.r_[cross_ext[:, 0], cross_ext[:, 1]], np.r_[mid, mid], cross_frame)
    cu, cv = _to_frame(xs, ys, frame)
    n = len(cross_ext)
    half = (cross_ext[:, 3] - cross_ext[:, 2]) / 2 + 1
    at = (cu[:n] + cu[n:]) / 2                                  # along this direction
    c_lo, c_hi = np.minimum(cv[:n], cv[n:]), np.maximum(cv[:n], cv[n:])
    out = 2.0
    hit = ((at[None] - half[None] > ext[:, :1] + 1) & (at[None] + half[None] < ext[:, 1:2] - 1)
           & (c_lo[None] <= ext[:, 3:4]) & (c_hi[None] >= ext[:, 2:3])
           & ((c_lo[None] <= ext[:, 2:3] - out) | (c_hi[None] >= ext[:, 3:4] + out)))
    frag, cross = np.nonzero(hit)
    cuts = {}
    for f in np.unique(frag):
        mine = cross[frag == f]
        cuts[int(f)] = [(c - w, c + w) for c, w in sorted(zip(at[mine], half[mine]))]
    return _cut(pixels, cuts, p, pixel)


def _cut(pixels, cuts: dict, p: StripParams, pixel: float):
    """The pieces of fragments between their cuts: ``cuts`` maps a fragment to its cuts, (lo, hi)
    ranges along (inclusive); the pixels under a cut belong to neither piece. Boxes and
    extents as :func:`_fragments` gives, of the pieces at least ``min_length`` long."""
    label, pts, u, v, _ = pixels
    if not cuts:
        return np.zeros((0, 4)), np.zeros((0, 4))
    keep_all = np.ones(len(label), bool)
    piece = np.zeros(len(label), np.int64)
    in_cut = np.zeros(len(label), bool)
    order = np.argsort(label, kind="stable")             # each fragment's pixels, in index order,
    by_label = label[order]                              # without a pass over all pixels per fragment
    for f, ranges in cuts.items():
        mine = order[np.searchsorted(by_label, f, "left"):np.searchsorted(by_label, f, "right")]
        uf = u[mine]
        under = np.zeros(len(uf), bool)
        for lo, hi in ranges:
            under |= (uf >= lo) & (uf <= hi)
        keep_all[mine[under]] = False
        in_cut[mine] = True
        piece[mine] = np.searchsorted(np.sort([(lo + hi) / 2 for lo, hi in ranges]), uf)
    split = in_cut & keep_all
    key = label[split].astype(np.int64) * (max(len(r) for r in cuts.values()) + 1) + piece[split]
    boxes, pext = _group(key, pts[split], u[split], v[split])
    long = pext[:, 1] - pext[:, 0] + 1 >= p.min_length / pixel
    return boxes[long], pext[long]


def _flange_pieces(ext: np.ndarray, pixels, mask: np.ndarray, p: StripParams, pixel: float):
    """The pieces of each fragment between the flange collars along it: boxes and extents as
    :func:`_fragments` gives, those at least ``min_length`` long.

    A collar is a short run along the fragment (at most :data:`FLANGE_LONGEST`, gaps of a pixel
    bridged) of occupied pixels in the band :data:`FLANGE_BESIDE` beyond the fragment's own on
    either side, three pixels at least, not at the fragment's ends. A small flange has no line of
    its own (the crossings of :func:`_pieces` do not see it), and a pipe run's strip goes on
    through it into the next pipe. A neighbour's line in that band is long, not a collar; the
    pixels under a collar belong to neither piece.
    """
    near, far = (max(1, int(round(d / pixel))) for d in FLANGE_BESIDE)
    longest = max(2, int(round(FLANGE_LONGEST / pixel)))
    rows = mask.shape[0]
    cuts = {}
    for f in range(len(ext)):
        u0, u1, a, b = (int(x) for x in ext[f])
        if u1 - u0 + 1 < 2 * p.min_length / pixel:          # too short for two pieces
            continue
        beside = mask[max(a - far, 0):max(a - near + 1, 0), u0:u1 + 1].sum(axis=0) \
            + mask[min(b + near, rows):min(b + far + 1, rows), u0:u1 + 1].sum(axis=0)
        on = beside > 0
        on[1:-1] |= on[:-2] & on[2:]                          # bridge one-pixel gaps
        edges = np.flatnonzero(np.diff(np.r_[0, on.astype(np.int8), 0]))
        mine = [(u0 + s0, u0 + s1 - 1) for s0, s1 in zip(edges[::2], edges[1::2])     # runs [s0, s1)
                if s1 - s0 <= longest and beside[s0:s1].sum() >= 3 and s0 > 2 and s1 < len(on) - 2]
        if mine:
            cuts[f] = mine
    return _cut(pixels, cuts, p, pixel)


#: a column of a fragment is off its band when its pixels reach this far (px, at least; or this
#: share of the band's width) beyond the band the fragment's columns hold at their median
BEND_TOLERANCE = (2, 0.25)


def _bent_end_pieces(ext: np.ndarray, pixels, p: StripParams, pixel: float):
    """Each fragment without its bent ends: boxes and extents as :func:`_fragments` gives, of the
    pieces at least ``min_length`` long.

    Per column along a fragment, the extent across of its pixels; the band is the median of the
    columns' extents. A bent end is the run of columns from an end whose extent leaves the band
    (by :data:`BEND_TOLERANCE`), one-column gaps bridged, at most a third of the fragment: an
    elbow's cut curving away from the strip, or a ring at the pipe's end the strip ran into.
    """
    label, pts, u, v, _ = pixels
    if not len(label):
        return np.zeros((0, 4)), np.zeros((0, 4))
    order = np.lexsort((u, label))
    lab, uu, vv = label[order], u[order], v[order]
    key = lab.astype(np.int64) * (int(uu.max()) + 1) + uu           # one key a fragment's column
    starts = np.flatnonzero(np.r_[True, np.diff(key) != 0])
    col_lab, col_u = lab[starts], uu[starts]
    lo, hi = np.minimum.reduceat(vv, starts), np.maximum.reduceat(vv, starts)
    first = np.flatnonzero(np.r_[True, np.diff(col_lab) != 0])
    last = np.r_[first[1:], len(col_lab)]
    cuts = {}
    for a, b in zip(first, last):
        f = int(col_lab[a])
        u0, u1 = ext[f, 0], ext[f, 1]
        if u1 - u0 + 1 < 1.5 * p.min_length / pixel:
            continue
        blo, bhi = np.median(lo[a:b]), np.median(hi[a:b])
        tol = max(BEND_TOLERANCE[0], BEND_TOLERANCE[1] * (bhi - blo + 1))
        off = (lo[a:b] < blo - tol) | (hi[a:b] > bhi + tol)
        cu = col_u[a:b]
        most = (u1 - u0 + 1) / 3
        mine = []
        for end, sign in ((0, 1), (len(off) - 1, -1)):
            k, last_off = end, None
            while 0 <= k < len(off) and abs(cu[k] - cu[end]) <= most:
                if off[k]:
                    last_off = k
                elif last_off is None or abs(k - last_off) > 1:
                    break
                k += sign
            if last_off is not None:
                mine.append((min(cu[end], cu[last_off]), max(cu[end], cu[last_off])))
        if mine:
            cuts[f] = mine
    return _cut(pixels, cuts, p, pixel)


def _chains(boxes: np.ndarray, ext: np.ndarray, gap: float):
    """Collinear fragments joined across gaps up to ``gap`` px: boxes, extents, fragment counts and
    the length the fragments cover."""
    n = len(boxes)
    covered = ext[:, 1] - ext[:, 0] + 1
    if gap <= 0 or n < 2:
        return boxes, ext, np.ones(n), covered
    c0, c1, a0, a1 = ext[:, 2], ext[:, 3], ext[:, 0], ext[:, 1]
    collinear = np.minimum(c1[:, None], c1[None]) - np.maximum(c0[:, None], c0[None]) >= -1
    apart = np.maximum(a0[:, None], a0[None]) - np.minimum(a1[:, None], a1[None])
    k, lab = connected_components(collinear & (apart <= gap), directed=False)
    cb = np.empty((k, 4))
    ce = np.empty((k, 4))
    for out, src, low in ((cb, boxes, (0, 1)), (ce, ext, (0, 2))):
        for j in range(4):
            fill, op = (np.inf, np.minimum) if j in low else (-np.inf, np.maximum)
            out[:, j] = fill
            op.at(out[:, j], lab, src[:, j])
    return cb, ce, np.bincount(lab, minlength=k).astype(float), np.bincount(lab, weights=covered, minlength=k)


def _most_alike(ce: np.ndarray, a: int, b: int, rest: np.ndarray) -> int:
    """Of the chains ``rest`` on chain ``b``'s line (its across start within a pixel: the whole
    line and its pieces), the one whose extent along is most like chain ``a``'s (by IoU along)."""
    same = rest[np.abs(ce[rest, 2] - ce[b, 2]) <= 1]
    lo, hi = np.maximum(ce[same, 0], ce[a, 0]), np.minimum(ce[same, 1], ce[a, 1])
    span = np.maximum(ce[same, 1], ce[a, 1]) - np.minimum(ce[same, 0], ce[a, 0]) + 1
    return int(same[int(np.argmax(np.clip(hi - lo + 1, 0, None) / span))])


def _pairs(cb: np.ndarray, ce: np.ndarray, nfrag: np.ndarray, covered: np.ndarray, *, gap_m: float,
           direction: int, max_gap: float, most_alike: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Each chain paired with the next one across (apart across, within ``max_gap`` px) that
    overlaps it along for half the shorter's length: the union boxes (k, 4) and their shape rows
    (k, N_SHAPE) as :func:`strip_candidates` lists them. With ``most_alike``, of the chains on that
    next line the one most like it along (:func:`_most_alike`): a piece between flanges pairs with
    the other side line's piece, not with the whole line."""
    length = ce[:, 1] - ce[:, 0] + 1
    order = np.argsort(ce[:, 2], kind="stable")
    pb, ps = [], []
    for i, a in enumerate(order):
        for b in order[i + 1:]:
            g = ce[b, 2] - ce[a, 3]
            if g > max_gap:          # sorted by the across start: the rest are further still
                break
            if g <= 0:              # overlapping across: not the other side of a pipe
                continue
            overlap = min(ce[a, 1], ce[b, 1]) - max(ce[a, 0], ce[b, 0])
            if overlap < 0.5 * min(length[a], length[b]):
                continue
            if most_alike:
                b = _most_alike(ce, a, b, order[i + 1:])
                g = ce[b, 2] - ce[a, 3]
            pb.append([min(cb[a, 0], cb[b, 0]), min(cb[a, 1], cb[b, 1]),
                       max(cb[a, 2], cb[b, 2]), max(cb[a, 3], cb[b, 3])])
            span = max(ce[a, 1], ce[b, 1]) - min(ce[a, 0], ce[b, 0]) + 1
            across = max(ce[a, 3], ce[b, 3]) - min(ce[a, 2], ce[b, 2]) + 1
            ps.append([1, gap_m, direction, nfrag[a] + nfrag[b], np.log(span), np.log(across),
                       (covered[a] + covered[b]) / (2 * span), np.log1p(max(g, 0.0)),
                       min(length[a], length[b]) / max(length[a], length[b]), np.nan])
            break
    return np.asarray(pb, float).reshape(-1, 4), np.asarray(ps, float).reshape(-1, N_SHAPE)


def strip_candidates(image: np.ndarray, params: StripParams | None = None, *,
                     pixel: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Strip candidates of one slice.

    Parameters
    ----------
    image : (h, w) uint8
        The slice (0 = empty).
    pixel : float
        Pixel size, m.

    Returns
    -------
    boxes : (n, 4) float64
        MOT boxes, each once.
    shape : (n, N_SHAPE) float64
        Per candidate: pair (1) or line (0), chain gap (m), direction index, fragments, log length
        and log width along the direction (px), share of the length the fragments cover, log(1 + the
        distance from one line of a pair to the other, px), the shorter line over the longer (1 for a line), and
        the box's mean grey level over its occupied pixels (filled in by :func:`strip_features`: NaN).
    """
    p = params or StripParams()
    img = np.asarray(image)
    # int32 rows and columns, and so the pixels behind each direction's fragments (in int64 they
    # were 40 bytes an occupied pixel a direction: a floor's 962 000 pixels, four directions, 1.3
    # times the cloud's xyz array)
    points = np.argwhere(img > 0).astype(np.int32)
    if not len(points):
        return np.zeros((0, 4)), np.zeros((0, N_SHAPE))
    max_gap = p.max_pair_gap / pixel
    out_b, out_s = [], []
    found: dict[int, tuple] = {}

    def direction(e: int) -> tuple:
        """The fragments of direction ``e``, found when first asked for."""
        if e not in found:
            found[e] = _fragments(points, p.directions[e], p, pixel)
        return found[e]

    for d, degrees in enumerate(p.directions):
        frag, fext, pixels, mask = direction(d)
        # its pixels and mask are read only now: let go after this pass (a floor's slice held four
        # directions' pixels at once, 80 bytes an occupied pixel); the boxes, extents and frame stay
        # for the directions across it
        found[d] = (frag, fext, (None, None, None, None, pixels[4]), None)
        if not len(frag):
            pixels = mask = None
            continue
        whole = fext
        if p.split_at_crossings:       # pieces join the fragments: chained and paired as they are
            perpendicular = [e for e, other in enumerate(p.directions) if (other - degrees) % 180 == 90]
            for e in perpendicular:
                cross = direction(e)
                pb, pe = _pieces(whole, pixels, cross[1], cross[2][4], p, pixel)
                frag, fext = np.concatenate([frag, pb]), np.concatenate([fext, pe])
                del cross
        if p.split_at_flanges:
            pb, pe = _flange_pieces(whole, pixels, mask, p, pixel)
            frag, fext = np.concatenate([frag, pb]), np.concatenate([fext, pe])
        if p.split_at_bends:
            pb, pe = _bent_end_pieces(whole, pixels, p, pixel)
            frag, fext = np.concatenate([frag, pb]), np.concatenate([fext, pe])
        pixels = mask = None
        for gap_m in p.chain_gaps:
            cb, ce, nfrag, covered = _chains(frag, fext, gap_m / pixel)
            length = ce[:, 1] - ce[:, 0] + 1
            width = ce[:, 3] - ce[:, 2] + 1
            n = len(cb)
            out_b.append(cb)
            out_s.append(np.column_stack([np.zeros(n), np.full(n, gap_m), np.full(n, d), nfrag, np.log(length),
                                          np.log(width), covered / length, np.zeros(n), np.ones(n),
                                          np.full(n, np.nan)]))
            pb, ps = _pairs(cb, ce, nfrag, covered, gap_m=gap_m, direction=d, max_gap=max_gap,
                            most_alike=p.split_at_flanges)
            if len(pb):
                out_b.append(pb)
                out_s.append(ps)
    if not out_b:
        return np.zeros((0, 4)), np.zeros((0, N_SHAPE))
    b, s = np.concatenate(out_b), np.concatenate(out_s)
    keep = (s[:, 4] >= np.log(p.min_length / pixel)) & (s[:, 4] - s[:, 5] >= np.log(p.min_aspect))
    b, s = b[keep], s[keep]
    key = b.astype(np.int64) @ np.array([1, 1 << 15, 1 << 30, 1 << 45], np.int64)
    first = np.sort(np.unique(key, return_index=True)[1])      # each box once, its first candidate's shape
    b, s = b[first], s[first]
    return np.column_stack([b[:, 0] + 1, b[:, 1] + 1, b[:, 2] - b[:, 0] + 1, b[:, 3] - b[:, 1] + 1]), s


def strip_features(image: np.ndarray, boxes: np.ndarray, shape: np.ndarray, integral: np.ndarray) -> np.ndarray:
    """(n, N_SHAPE + n_context()) classifier rows: the shape (with its mean grey level) and the
    context features of each box; ``integral`` is the slice's occupancy integral."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    s = np.array(shape, float).reshape(len(b), N_SHAPE)
    if len(b):
        img = np.asarray(image)
        # exact integer sums: in 32 bits while they fit (half the memory of float64)
        grey = cv2.integral(img, sdepth=cv2.CV_32S if img.size * 255 < 2**31 else cv2.CV_64F)
        x0, y0 = (b[:, 0] - 1).astype(np.int64), (b[:, 1] - 1).astype(np.int64)
        x1, y1 = x0 + b[:, 2].astype(np.int64), y0 + b[:, 3].astype(np.int64)
        total = (grey[y1, x1].astype(np.float64) - grey[y0, x1] - grey[y1, x0] + grey[y0, x0])
        occupied = (integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]).astype(float)
        s[:, -1] = total / np.maximum(occupied, 1)
    return np.concatenate([s, context_features(integral, b)], axis=1)


#: classifier features per candidate
N_FEATURES = N_SHAPE + n_context(True)


def strip_rows(image: np.ndarray, integral: np.ndarray, params: StripParams, *,
               pixel: float) -> tuple[np.ndarray, np.ndarray]:
    """Boxes (n, 4) and classifier rows (n, N_FEATURES) of one slice's candidates."""
    boxes, shape = strip_candidates(image, params, pixel=pixel)
    return boxes, strip_features(image, boxes, shape, integral)


#: relation features per candidate (see :func:`strip_relations`)
N_RELATIONS = 6

#: share of a candidate's box inside another's for the other to hold it
HELD = 0.8


def strip_relations(boxes: np.ndarray, probability: np.ndarray) -> np.ndarray:
    """What the other candidates of a slice say of each one.

    Parameters
    ----------
    boxes : (n, 4) float64
        One slice's candidates, MOT boxes.
    probability : (n,) float64
        Their first probabilities.

    Returns
    -------
    (n, N_RELATIONS) float64
        Per candidate: the best probability of a larger candidate (by 1.2x the area) holding it
        (``HELD`` of its area inside), of a smaller one it holds, of another at IoU >= 0.5; how
        many at IoU >= 0.3 score higher; how many it holds score >= 0.5; its own probability
        (0 where there is none).
    """
    b = np.asarray(boxes, float).reshape(-1, 4)
    q = np.asarray(probability, float).ravel()
    n = len(b)
    out = np.zeros((n, N_RELATIONS))
    if not n:
        return out
    inter = intersection_matrix(b, b)
    area = b[:, 2] * b[:, 3]
    inside = inter / area[:, None]                      # [i, j]: share of i inside j
    iou = iou_matrix(b, b)
    other = ~np.eye(n, dtype=bool)
    held_by = (inside >= HELD) & (area[None] > 1.2 * area[:, None])
    holds = held_by.T
    qq = np.broadcast_to(q[None], (n, n))
    out[:, 0] = np.where(held_by, qq, 0).max(axis=1)
    out[:, 1] = np.where(holds, qq, 0).max(axis=1)
    out[:, 2] = np.where((iou >= 0.5) & other, qq, 0).max(axis=1)
    out[:, 3] = ((iou >= 0.3) & other & (qq > q[:, None])).sum(axis=1)
    out[:, 4] = (holds & (qq >= 0.5)).sum(axis=1)
    out[:, 5] = q
    return out


class StripStage:
    """Strip proposals scored by boosted trees (ours; the cascade merges them with its own).

    Parameters
    ----------
    params : StripParams
    trees : BoostedTrees
        Fitted on :func:`strip_features` rows (1: the candidate is a variant ingredient's box).
    pixel : float
        The slices' pixel size, m.
    context : BoostedTrees, optional
        Fitted on those rows with their :func:`strip_relations` after them; its probability is the
        score when there is one.
    """

    def __init__(self, params: StripParams, trees: BoostedTrees, *, pixel: float,
                 context: BoostedTrees | None = None) -> None:
        if trees.n_features_ != N_FEATURES:
            raise ParameterError(f"the strip classifier reads {trees.n_features_} features, the stage gives "
                                 f"{N_FEATURES}")
        if context is not None and context.n_features_ != N_FEATURES + N_RELATIONS:
            raise ParameterError(f"the strips' context classifier reads {context.n_features_} features, the stage "
                                 f"gives {N_FEATURES + N_RELATIONS}")
        self.params = params
        self.trees = trees
        self.context = context
        self.pixel = float(pixel)

    def score_rows(self, boxes: np.ndarray, X: np.ndarray) -> np.ndarray:
        """(n,) probabilities of one slice's candidates, boxes (n, 4) and rows (n, N_FEATURES)."""
        if not len(boxes):
            return np.zeros(0)
        p = self.trees.predict_proba(X)
        if self.context is None:
            return p
        return self.context.predict_proba(np.concatenate([X, strip_relations(boxes, p)], axis=1))

    def score(self, image: np.ndarray, integral: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (n, 4) and probabilities (n,) of one slice's candidates."""
        boxes, X = strip_rows(image, integral, self.params, pixel=self.pixel)
        return boxes, self.score_rows(boxes, X)
