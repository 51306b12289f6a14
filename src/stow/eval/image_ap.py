"""Image AP: pycocotools' COCO mask AP with every frame of every video as one image, so that segmentation is
scored without tracking (an identity swap costs nothing here, unlike video AP).

Each ground-truth track's non-null mask in a frame is one annotation; each predicted track's non-null mask is
one detection carrying the track's score. COCOeval's defaults hold: at most 100 detections per image.
"""

from __future__ import annotations

import contextlib
import io

from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from stow.eval.inputs import Inputs, ScoredTrack


def _frame_annotations(tracks: list[ScoredTrack], image_ids: dict, with_score: bool) -> list[dict]:
    """One COCO annotation per (track, frame where it appears), ids from 1 as COCOeval needs."""
    out = []
    for track in tracks:
        entry = track.entry
        for t, mask in enumerate(track.masks):
            if mask is None:
                continue
            ann = {"id": len(out) + 1, "image_id": image_ids[entry["video_id"], t], "category_id": entry["category_id"],
                   "segmentation": mask.rle, "area": float(mask.area), "bbox": mask.box, "iscrowd": 0}
            if with_score:
                ann["score"] = float(entry["score"])
            out.append(ann)
    return out


def _coco(images: list[dict], categories: list[dict], annotations: list[dict]) -> COCO:
    coco = COCO()
    coco.dataset = {"images": images, "categories": categories, "annotations": annotations}
    coco.createIndex()
    return coco


def image_ap(inputs: Inputs) -> dict:
    """COCO mask AP (IoU 0.50:0.95) and AP50 over all frames; -1 where there is no ground truth."""
    images, image_ids = [], {}
    for video in inputs.videos:
        for t in range(video.length):
            image_ids[video.id, t] = len(images) + 1
            images.append({"id": len(images) + 1, "height": video.shape[0], "width": video.shape[1]})
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools reports progress on stdout
        truth = _coco(images, inputs.categories, _frame_annotations(inputs.truth, image_ids, with_score=False))
        detections = _coco(images, inputs.categories, _frame_annotations(inputs.predicted, image_ids, with_score=True))
        evaluator = COCOeval(truth, detections, iouType="segm")
        evaluator.evaluate()
        evaluator.accumulate()
        evaluator.summarize()
    return {"AP": float(evaluator.stats[0]), "AP50": float(evaluator.stats[1])}
