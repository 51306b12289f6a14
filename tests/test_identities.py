"""Each annotation follows one physical object through the whole sequence."""

from __future__ import annotations

import numpy as np

from stow.data import ytvis


def _project(video, point):
    k = np.array(video["camera"]["intrinsics"])
    cam_to_world = np.array(video["camera"]["cam_to_world"])
    local = cam_to_world[:3, :3].T @ (np.asarray(point) - cam_to_world[:3, 3])
    uv = k @ local
    return uv[:2] / uv[2]


def _tracks(root):
    data = ytvis.load(root / "annotations.json")
    for video in data["videos"]:
        yield video, {a["id"]: a for a in data["annotations"] if a["video_id"] == video["id"]}


def test_masks_sit_where_their_objects_are(tabletop_dir, shelf_dir):
    checked = 0
    for root in (tabletop_dir, shelf_dir):
        for video, tracks in _tracks(root):
            for t, frame in enumerate(video["frames"]):
                for oid, state in frame["objects"].items():
                    seg = tracks[int(oid)]["segmentations"][t]
                    if state["visible_fraction"] < 0.95 or seg is None:
                        continue
                    x, y, w, h = ytvis.mask_area_and_box(seg)[1]
                    u, v = _project(video, state["pose"][:3])
                    assert x - 2 <= u <= x + w + 2 and y - 2 <= v <= y + h + 2, (root.name, video["id"], t, oid)
                    checked += 1
    assert checked > 10


def test_untouched_objects_keep_their_mask(tabletop_dir, shelf_dir):
    compared = 0
    for root in (tabletop_dir, shelf_dir):
        for video, tracks in _tracks(root):
            frames = video["frames"]
            for t in range(1, len(frames)):
                for oid, now in frames[t]["objects"].items():
                    before = frames[t - 1]["objects"].get(oid)
                    if before is None or min(now["visible_fraction"], before["visible_fraction"]) < 0.9:
                        continue
                    if np.linalg.norm(np.subtract(now["pose"][:3], before["pose"][:3])) > 0.003:
                        continue
                    a, b = (ytvis.decode_mask(tracks[int(oid)]["segmentations"][s]) for s in (t - 1, t))
                    assert (a & b).sum() / (a | b).sum() > 0.7, (root.name, video["id"], t, oid)
                    compared += 1
    assert compared > 3


def test_lifetime_follows_the_events(tabletop_dir, shelf_dir):
    for root in (tabletop_dir, shelf_dir):
        for video, tracks in _tracks(root):
            present = set()
            for t, frame in enumerate(video["frames"]):
                present |= set(frame["events"]["added"])
                present -= set(frame["events"]["removed"])
                assert {int(i) for i in frame["objects"]} == present
                for oid, track in tracks.items():
                    if oid not in present:
                        assert track["segmentations"][t] is None
                    elif frame["objects"][str(oid)]["visible_fraction"] > 0.5:
                        assert track["segmentations"][t] is not None
