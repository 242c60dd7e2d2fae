"""The README's picture of proposals: hits, false proposals and missed ingredients on a few slices.

    .venv/bin/python docs/proposal_figures.py SEQ [--model MODEL] [-o docs/proposals_medium.png]

Runs the model on the slices of SEQ with the most counting ingredients, matches its proposals to
the gt (IoU >= 0.5, as ``slicetrack evaluate proposals``) and draws: green, a proposal that found
an ingredient; red, a false proposal; blue, an ingredient no proposal found.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from slicetrack.datasets import SequenceFolder
from slicetrack.detection.proposals import sequence_detector
from slicetrack.evaluation.proposals import match_frame, sequence_truth

DOCS = Path(__file__).resolve().parent


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("sequence")
    ap.add_argument("--model", default=None)
    ap.add_argument("-o", "--output", default=str(DOCS / "proposals_medium.png"))
    ap.add_argument("-n", type=int, default=4)
    args = ap.parse_args()
    folder = SequenceFolder(args.sequence)
    detector, _ = sequence_detector(folder, args.model)
    truth = sequence_truth(folder)
    busy = sorted(truth, key=lambda f: -int((truth[f].flags == 1).sum()))
    picks = sorted(busy[: 4 * args.n: 4])[: args.n]        # busy, and not neighbours of each other
    tiles = []
    for f in picks:
        img = folder.read_image(f)
        det = detector.detect(img)
        t = truth[f]
        m = match_frame(t, det.boxes, det.scores)
        view = cv2.cvtColor(255 - img, cv2.COLOR_GRAY2BGR)
        view = cv2.erode(view, np.ones((2, 2), np.uint8))

        def box(b, colour, width):
            l, tp, w, h = (int(round(v)) for v in b)
            cv2.rectangle(view, (l - 1, tp - 1), (l + w - 2, tp + h - 2), colour, width)

        for g in np.flatnonzero((t.flags == 1) & ~np.isfinite(m.hit_score)):
            box(t.boxes[g], (220, 120, 0), 3)
        for b, k in zip(det.boxes, m.kind):
            if k == 1:
                box(b, (40, 170, 40), 3)
            elif k == 0:
                box(b, (30, 30, 220), 3)
        hits = int((m.kind == 1).sum())
        tile = cv2.resize(view, (760, int(760 * view.shape[0] / view.shape[1])), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, f"frame {f}: {hits} of {int((t.flags == 1).sum())} found, {int((m.kind == 0).sum())} false",
                    (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (20, 20, 20), 1, cv2.LINE_AA)
        tiles.append(tile)
    h = max(t.shape[0] for t in tiles)
    tiles = [cv2.copyMakeBorder(t, 0, h - t.shape[0], 0, 6, cv2.BORDER_CONSTANT, value=(255, 255, 255)) for t in tiles]
    rows = [np.concatenate(tiles[i:i + 2], axis=1) for i in range(0, len(tiles), 2)]
    w = max(r.shape[1] for r in rows)
    rows = [cv2.copyMakeBorder(r, 0, 6, 0, w - r.shape[1], cv2.BORDER_CONSTANT, value=(255, 255, 255)) for r in rows]
    cv2.imwrite(args.output, np.concatenate(rows, axis=0))
    print(args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
