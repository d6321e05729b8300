"""The per-part breakdown of mOSD scores (fixtures.mosd.part_breakdown, the real-scans
benchmark's ``--parts``) against brute force on random labellings."""

from __future__ import annotations

import numpy as np
import pytest

from fixtures.mosd import mosd_scores, part_breakdown


@pytest.mark.parametrize("seed", range(3))
def test_part_breakdown_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 3000
    truth = rng.choice([0, 1, 2, 20, 21, 30, 40], n)
    ids = rng.integers(-1, 12, n)
    boxes = {50: [3, 4], 51: [7, 8, 9]}
    types = {i: ("plane" if i % 2 else "cylinder") for i in range(12)}
    rows = part_breakdown(truth, ids, boxes, types, top=3)
    _, ious = mosd_scores(truth, ids)
    _, box_ious = mosd_scores(truth, ids, boxes)
    assert [r["label"] for r in rows] == [20, 21, 30, 40]
    for r, iou, biou in zip(rows, ious, box_ious):
        part = truth == r["label"]
        assert r["points"] == part.sum()
        assert r["unmodelled"] == pytest.approx(np.mean(ids[part] < 0))
        assert r["iou"] == iou and r["iou_with_boxes"] == biou
        # brute force: every primitive's points on the part, largest first (ties by id)
        on = {i: int(np.sum(part & (ids == i))) for i in range(12)}
        expect = sorted((i for i in on if on[i] > 0), key=lambda i: (-on[i], i))[:3]
        assert [h["id"] for h in r["holders"]] == expect
        for h in r["holders"]:
            assert h["on_part"] == on[h["id"]] and h["points"] == np.sum(ids == h["id"])
            assert h["type"] == types[h["id"]]
        # the best holder is the primitive mosd_scores takes: its IoU is the part's
        best = r["holders"][0]
        assert iou == pytest.approx(best["on_part"] / (r["points"] + best["points"] - best["on_part"]))


def test_part_breakdown_of_a_part_nothing_holds():
    truth = np.array([1, 1, 20, 20])
    rows = part_breakdown(truth, np.array([0, 0, -1, -1]))
    assert rows == [{"label": 20, "points": 2, "unmodelled": 1.0, "iou": 0.0, "iou_with_boxes": 0.0,
                     "holders": []}]
