"""The ring stage: large upright cylinders found in a slice by their geometry."""

from __future__ import annotations

import numpy as np
import pytest

from slicetrack.detection.cascade import CascadeDetector, Thresholds
from slicetrack.detection.rings import RingParams, RingStage, find_rings
from slicetrack.errors import ParameterError
from slicetrack.geometry.boxes import iou_matrix

PIXEL = 0.01


def ring_image(rng, *, shape=(400, 500), centre=(250.0, 200.0), radius=80.0, sigma=0.5, span=(0.0, 2 * np.pi),
               n=3000, image=None):
    """A slice with the points of a ring (px; ``sigma`` px of radial noise) over an angle ``span``,
    and the MOT box of its pixels."""
    img = np.zeros(shape, np.uint8) if image is None else image
    a = rng.uniform(*span, n)
    r = radius + rng.normal(0, sigma, n)
    xs = np.floor(centre[0] + r * np.cos(a)).astype(int)
    ys = np.floor(centre[1] + r * np.sin(a)).astype(int)
    ok = (xs >= 0) & (ys >= 0) & (xs < shape[1]) & (ys < shape[0])
    xs, ys = xs[ok], ys[ok]
    img[ys, xs] = 200
    box = np.array([xs.min() + 1, ys.min() + 1, xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)
    return img, box


def test_a_half_ring_is_found_with_its_centre_radius_and_box():
    rng = np.random.default_rng(0)
    img, box = ring_image(rng, span=(-0.5 * np.pi, 0.6 * np.pi))       # seen from one side: 200 degrees
    rings = find_rings(img, pixel=PIXEL)
    assert len(rings) == 1
    r = rings[0]
    assert abs(r.cx - 250) < 1.5 and abs(r.cy - 200) < 1.5 and abs(r.radius - 80) < 1.5
    assert 0.5 <= r.coverage <= 0.62
    assert iou_matrix(r.box[None], box[None])[0, 0] > 0.95


def test_a_thick_noisy_ring_is_found():
    """10 % noise (sigma a tenth of the radius) leaves a fuzzy annulus the cascade's windows miss."""
    rng = np.random.default_rng(1)
    img, box = ring_image(rng, radius=70.0, sigma=7.0, n=6000)
    rings = find_rings(img, pixel=PIXEL)
    assert len(rings) == 1
    r = rings[0]
    assert abs(r.radius - 70) < 3 and abs(r.cx - 250) < 3 and abs(r.cy - 200) < 3
    assert r.band > 10                                      # the band follows the noise
    assert iou_matrix(r.box[None], box[None])[0, 0] > 0.8


def test_the_sparse_far_side_of_a_vessel_joins_its_box():
    """The far side is a component of its own (beyond the link); the ring's box holds it."""
    rng = np.random.default_rng(2)
    img, near = ring_image(rng, radius=150.0, span=(-0.6 * np.pi, 0.6 * np.pi), n=4000, shape=(400, 600),
                           centre=(300.0, 200.0))
    a = np.linspace(0.75 * np.pi, 1.25 * np.pi, 25)
    xs, ys = np.floor(300 + 150 * np.cos(a)).astype(int), np.floor(200 + 150 * np.sin(a)).astype(int)
    img[ys, xs] = 80
    rings = find_rings(img, pixel=PIXEL)
    assert len(rings) == 1
    assert rings[0].box[0] <= xs.min() + 1 < near[0] - 100


def _not_a_ring(what: str, rng) -> np.ndarray:
    img = np.zeros((400, 500), np.uint8)
    yy, xx = np.mgrid[:400, :500]
    if what == "disc":
        img[(xx - 250) ** 2 + (yy - 200) ** 2 <= 80 ** 2] = 200
    elif what == "ring around a blob":
        img, _ = ring_image(rng, radius=90.0)
        img[(xx - 250) ** 2 + (yy - 200) ** 2 <= 45 ** 2] = 200
    elif what == "elbow":
        img, _ = ring_image(rng, span=(0.0, 0.5 * np.pi))
    elif what == "half ring and chord":
        img, _ = ring_image(rng, span=(-0.5 * np.pi, 0.5 * np.pi))
        img[120:281, 250] = 200
    elif what == "lines":
        img[150, 100:400] = img[230, 100:400] = 200
    elif what == "square":
        img[120, 150:350] = img[320, 150:350] = img[120:321, 150] = img[120:321, 350] = 200
    elif what == "ellipse":                      # a 45-degree pipe's cut, 1.4 : 1
        a = rng.uniform(0, 2 * np.pi, 3000)
        img[np.floor(200 + 60 * np.sin(a)).astype(int), np.floor(250 + 85 * np.cos(a)).astype(int)] = 200
    else:                                        # scattered points
        img[rng.integers(100, 300, 800), rng.integers(150, 350, 800)] = 200
    return img


@pytest.mark.parametrize("what, admitted_by", [
    ("disc", {"max_band": 0.99}),                        # a box's face, a platform: a thick band
    ("ring around a blob", {"max_interior": 1e9}),       # the interior is not empty
    ("half ring and chord", {"max_interior": 1e9}),
    ("elbow", {"min_coverage": 0.2}),                    # an elbow's arc spans 90 degrees
    ("lines", None), ("square", None), ("ellipse", None), ("scatter", None)])
def test_what_is_no_ring_is_refused(what, admitted_by):
    """Shapes that are no upright cylinder's ring give none; where one test alone refuses a shape,
    that test relaxed lets it through (each test does its part)."""
    img = _not_a_ring(what, np.random.default_rng(3))
    assert find_rings(img, pixel=PIXEL) == []
    if admitted_by is not None:
        assert len(find_rings(img, pixel=PIXEL, params=RingParams(**admitted_by))) == 1


def test_small_rings_are_left_to_the_cascade_and_the_same_slice_gives_the_same_rings():
    rng = np.random.default_rng(4)
    small, _ = ring_image(rng, radius=6.0, n=300)                      # 6 cm: below min_radius
    assert find_rings(small, pixel=PIXEL) == []
    img, _ = ring_image(rng, radius=60.0, centre=(120.0, 150.0))
    img, _ = ring_image(rng, radius=90.0, centre=(350.0, 220.0), image=img)
    a, b = find_rings(img, pixel=PIXEL), find_rings(img, pixel=PIXEL)
    assert len(a) == 2
    assert [(r.cx, r.cy, r.radius) for r in a] == [(r.cx, r.cy, r.radius) for r in b]
    assert find_rings(np.zeros((50, 50), np.uint8), pixel=PIXEL) == []


def test_parameters_are_checked():
    with pytest.raises(ParameterError):
        RingParams(min_radius=0.5, max_radius=0.2)
    with pytest.raises(ParameterError):
        RingParams(min_coverage=0.0)
    with pytest.raises(ParameterError):
        RingStage(RingParams(), pixel=0.0)
    assert RingParams.from_json(RingParams(link=0.03).to_json()) == RingParams(link=0.03)


def test_the_cascade_merges_rings_into_its_proposals():
    """A ring joins the proposals labelled invariant, scored at or above the final threshold; a
    window the cascade scored higher on the same ring wins the NMS."""
    rng = np.random.default_rng(5)
    img, box = ring_image(rng, radius=100.0, span=(-0.5 * np.pi, 0.5 * np.pi))
    empty = {"windows": np.zeros((0, 4)), "root": np.zeros(0), "parts": np.zeros(0), "ferns": np.zeros(0),
             "verifier": np.zeros(0), "variant": np.zeros(0), "scanned": 0, "occupied": 0, "image": img}
    thresholds = Thresholds(root=-1.0, parts=0.0, ferns=0.6, nms_iou=0.4)
    plain = CascadeDetector(None, None, np.zeros(3), thresholds=thresholds)
    assert len(plain.decide(empty).boxes) == 0
    det = plain.with_rings(RingStage(RingParams(), pixel=PIXEL))
    d = det.decide(empty)
    assert len(d.boxes) == 1 and d.orientation == ("invariant",) and d.bands.tolist() == [-2]
    assert 0.6 <= d.scores[0] <= 0.8 and np.isnan(d.part_scores[0])
    assert d.stages["rings"] == 1 and d.stages["proposals"] == 1
    assert iou_matrix(d.boxes, box[None])[0, 0] > 0.9
    # a cascade window on the ring scored higher: it stays, the ring is suppressed
    s = dict(empty, windows=box[None], root=np.zeros(1), parts=np.ones(1), ferns=np.array([0.95]),
             verifier=np.full(1, np.nan), variant=np.zeros(1), scanned=1, occupied=1)
    d = det.decide(s)
    assert len(d.boxes) == 1 and d.scores[0] > 0.95 and np.isfinite(d.part_scores[0])


def ellipse_image(rng, *, minor=60.0, aspect=1.45, angle=30.0, span=(0.0, 2 * np.pi), sigma=0.5, n=3000,
                  shape=(400, 500), centre=(250.0, 200.0)):
    """A slice with the cut of a tilted pipe: an ellipse of ``minor`` half-axis px and ``aspect``,
    its major axis ``angle`` degrees from the x axis, seen over the angle ``span`` (``sigma`` px of
    noise on either half-axis), and the MOT box of its pixels."""
    img = np.zeros(shape, np.uint8)
    a = rng.uniform(*span, n)
    u = (aspect * minor + rng.normal(0, sigma, n)) * np.cos(a)
    v = (minor + rng.normal(0, sigma, n)) * np.sin(a)
    t = np.radians(angle)
    xs = np.floor(centre[0] + u * np.cos(t) - v * np.sin(t)).astype(int)
    ys = np.floor(centre[1] + u * np.sin(t) + v * np.cos(t)).astype(int)
    img[ys, xs] = 200
    box = np.array([xs.min() + 1, ys.min() + 1, xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)
    return img, box


@pytest.mark.parametrize("angle, span, sigma", [
    (0.0, (0.0, 2 * np.pi), 0.5), (30.0, (0.0, 2 * np.pi), 6.0),        # whole, sharp and at 10 % noise
    (75.0, (0.2, 3.6), 0.5), (30.0, (0.2, 3.6), 6.0)])                  # seen from one side
def test_a_tilted_pipes_ellipse_is_found_with_its_axes_and_box(angle, span, sigma):
    """A 45-degree pipe cuts an ellipse of about 1.45 : 1; with ellipses on, it is one ring of its
    minor half-axis, aspect and direction, boxed as its pixels are."""
    img, box = ellipse_image(np.random.default_rng(6), angle=angle, span=span, sigma=sigma)
    rings = find_rings(img, pixel=PIXEL, params=RingParams(max_aspect=2.0))
    assert len(rings) == 1
    r = rings[0]
    tol = 2.0 if sigma < 1 or span[1] > 6 else 4.0          # a noisy half ellipse pins its axes less
    assert abs(r.cx - 250) < tol and abs(r.cy - 200) < tol
    assert abs(r.radius - 60) < tol and abs(r.aspect - 1.45) < 0.05
    assert -np.pi / 2 <= r.angle < np.pi / 2
    assert abs((np.degrees(r.angle) - angle + 90) % 180 - 90) < 3           # a direction, modulo 180
    assert iou_matrix(r.box[None], box[None])[0, 0] > 0.9


def test_ellipses_are_looked_for_only_up_to_their_aspect_and_only_when_asked():
    rng = np.random.default_rng(7)
    tilted, _ = ellipse_image(rng, aspect=1.45)
    assert find_rings(tilted, pixel=PIXEL, params=RingParams(max_aspect=1.0)) == []
    flat, _ = ellipse_image(rng, aspect=2.6)                            # beyond 2: a pipe near the slices
    assert find_rings(flat, pixel=PIXEL, params=RingParams(max_aspect=2.0)) == []
    with pytest.raises(ParameterError):
        RingParams(max_aspect=0.9)


@pytest.mark.parametrize("what", ["disc", "ring around a blob", "half ring and chord", "elbow", "lines", "square",
                                  "scatter"])
def test_with_ellipses_on_what_is_no_ring_is_still_refused(what):
    img = _not_a_ring(what, np.random.default_rng(3))
    assert find_rings(img, pixel=PIXEL, params=RingParams(max_aspect=2.0)) == []


def test_with_ellipses_on_a_ring_stays_a_circle_and_its_draws_are_the_circles_own():
    """A ring is still found as a circle with ellipses on, with the very same circle: the ellipses
    draw from a stream of their own."""
    rng = np.random.default_rng(8)
    for sigma in (0.5, 7.0):                                     # 1 and 10 % noise
        img, _ = ring_image(rng, radius=70.0, sigma=sigma, span=(-0.5 * np.pi, 0.6 * np.pi), n=4000)
        off = find_rings(img, pixel=PIXEL)
        on = find_rings(img, pixel=PIXEL, params=RingParams(max_aspect=2.0))
        assert len(on) == 1 and on[0].aspect == 1.0
        assert (on[0].cx, on[0].cy, on[0].radius) == (off[0].cx, off[0].cy, off[0].radius)


def test_the_conic_through_five_points_of_an_ellipse_is_that_ellipse():
    from slicetrack.detection.rings import _ellipses_through
    rng = np.random.default_rng(9)
    a = rng.uniform(0, 2 * np.pi, (200, 5))
    major, minor = rng.uniform(1.2, 3.0, 200), rng.uniform(0.3, 1.0, 200)
    phi, cx, cy = rng.uniform(-np.pi / 2, np.pi / 2, 200), rng.normal(0, 1, 200), rng.normal(0, 1, 200)
    u, v = major[:, None] * np.cos(a), minor[:, None] * np.sin(a)
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    pts = np.stack([cx[:, None] + c * u - s * v, cy[:, None] + s * u + c * v], axis=-1)
    ux, uy, A, B, P = _ellipses_through(pts)
    ok = np.isfinite(A)
    assert ok.mean() > 0.95                                     # near-degenerate draws (points bunched) aside
    assert np.allclose(ux[ok], cx[ok], atol=1e-5) and np.allclose(uy[ok], cy[ok], atol=1e-5)
    assert np.allclose(A[ok], major[ok], atol=1e-5) and np.allclose(B[ok], minor[ok], atol=1e-5)
    assert np.allclose(np.sin(2 * (P[ok] - phi[ok])), 0, atol=1e-5) and np.allclose(np.cos(2 * (P[ok] - phi[ok])), 1)
    hyperbola = np.stack([np.linspace(1, 3, 5), 1 / np.linspace(1, 3, 5)], axis=-1)[None]
    assert np.isnan(_ellipses_through(hyperbola)[2]).all()
