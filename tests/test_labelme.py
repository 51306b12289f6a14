"""labelme files in and out: `stow data import labelme` on files laid out as labelme writes them, its
refusals, and the pre-label round trip `stow track --labelme` -> labelme files -> import."""

from __future__ import annotations

import base64
import json
import shutil
import tracemalloc

import cv2
import numpy as np
import pytest
from conftest import tiny_weights

from stow.cli import main
from stow.data import ytvis
from stow.data.check import check_dataset
from stow.data.images import frame_stems
from stow.data.import_labelme import import_labelme
from stow.data.labelme import frame_shapes, label_file_json, with_holes, write_label_file


def write_as_labelme(path, image_name, height, width, shapes, image_data=None):
    """A labelme file laid out as labelme 7.9.1 writes one (key order, indent 2, non-ASCII kept);
    shapes are (label, group_id, shape_type, points)."""
    payload = {"version": "7.9.1", "flags": {}, "shapes": [
        {"label": label, "points": [[float(x), float(y)] for x, y in points], "group_id": group, "description": "",
         "shape_type": kind, "flags": {}, "mask": None} for label, group, kind, points in shapes],
        "imagePath": image_name, "imageData": image_data, "imageHeight": height, "imageWidth": width}
    path.write_text(json.dumps(payload, ensure_ascii=False, indent=2), encoding="utf-8")


def frames_of(tabletop_dir, folder, count):
    """`count` rendered frames copied into `folder` as NN.png; their (height, width)."""
    folder.mkdir(parents=True)
    video = ytvis.load(tabletop_dir / "annotations.json")["videos"][0]
    for t, name in enumerate(video["file_names"][:count]):
        shutil.copy(tabletop_dir / name, folder / f"{t:02d}.png")
    return video["height"], video["width"]


MUG = [(10, 10), (30, 10), (30, 25), (10, 25)]  # integer vertices: the polygon is exactly this box, edges included
TWO_PARTS = ([(50, 40), (60, 40), (60, 50)], [(70, 40), (80, 40), (80, 50)])


def test_import_turns_shapes_into_tracked_objects(tabletop_dir, tmp_path, capsys):
    """Two sequences in sub-folders; both identity styles ('tasse-é' labels; 'item' + group ids), a
    rectangle, a circle, an object in two parts, one leaving and one overlapping another."""
    root = tmp_path / "labelled"
    height, width = frames_of(tabletop_dir, root / "a", 3)
    frames_of(tabletop_dir, root / "b", 2)
    a_frames = [
        [("tasse-é", None, "polygon", MUG), ("item", 1, "rectangle", [(40, 5), (35, 15)]),
         ("item", 2, "circle", [(70, 20), (70, 28)])],
        [("item", 2, "circle", [(70, 20), (70, 28)]), ("tasse-é", None, "polygon", MUG)],  # item 1 has gone
        [("item", 7, "polygon", TWO_PARTS[0]), ("item", 7, "polygon", TWO_PARTS[1]),
         ("tasse-é", None, "polygon", MUG), ("item", 2, "rectangle", [(20, 20), (40, 30)])],  # over the mug
    ]
    for t, shapes in enumerate(a_frames):
        write_as_labelme(root / "a" / f"{t:02d}.json", f"{t:02d}.png", height, width, shapes)
    for t in range(2):
        write_as_labelme(root / "b" / f"{t:02d}.json", f"{t:02d}.png", height, width,
                         [("bowl", None, "polygon", [(5, 5), (40, 5), (20, 40)])])
    out = tmp_path / "dataset"
    assert main(["data", "import", "labelme", str(root), "--out", str(out)]) == 0
    assert "valid" in capsys.readouterr().out
    summary = check_dataset(out, progress=False)
    assert (summary.videos, summary.frames, summary.objects) == (2, 5, 5)
    data = ytvis.load(out / "annotations.json")
    a = {(x["identity"]["label"], x["identity"]["group_id"]): x for x in data["annotations"] if x["video_id"] == 1}
    assert set(a) == {("tasse-é", None), ("item", 1), ("item", 2), ("item", 7)}
    masks = {key: [ytvis.decode_mask(s) if s else None for s in x["segmentations"]] for key, x in a.items()}

    mug = np.zeros((height, width), bool)
    mug[10:26, 10:31] = True
    assert np.array_equal(masks["tasse-é", None][0], mug) and np.array_equal(masks["tasse-é", None][1], mug)
    item_2 = np.zeros((height, width), bool)
    item_2[20:31, 20:41] = True
    assert np.array_equal(masks["item", 2][2], item_2)  # drawn after the mug, so it wins the overlap
    assert np.array_equal(masks["tasse-é", None][2], mug & ~item_2)
    assert [m is None for m in masks["item", 1]] == [False, True, True]
    box = np.zeros((height, width), bool)
    box[5:16, 35:41] = True  # corners given in either order, both edges included
    assert np.array_equal(masks["item", 1][0], box)
    ys, xs = np.mgrid[:height, :width]
    distance = np.hypot(xs - 70, ys - 20)  # the circle: centre (70, 20), a rim point 8 pixels below
    drawn = masks["item", 2][0]
    assert drawn[distance < 7.5].all() and not drawn[distance > 8.5].any()
    parts = masks["item", 7][2]
    assert cv2.connectedComponents(parts.astype(np.uint8))[0] == 3  # background and the two parts of one object
    video = data["videos"][0]
    assert video["name"] == "a" and video["file_names"][0] == "videos/a/rgb/00.png"
    assert (out / video["file_names"][0]).read_bytes() == (root / "a" / "00.png").read_bytes()

    shutil.rmtree(root / "b")
    (root / "a").rename(tmp_path / "flat")  # one folder of frames: one sequence, named after it
    assert main(["data", "import", "labelme", str(tmp_path / "flat"), "--out", str(out)]) == 0  # replaces the import
    assert [v["name"] for v in ytvis.load(out / "annotations.json")["videos"]] == ["flat"]


def _one_frame(tmp_path, tabletop_dir, shapes, **changes):
    root = tmp_path / "labelled"
    height, width = frames_of(tabletop_dir, root, 1)
    write_as_labelme(root / "00.json", "00.png", changes.pop("height", height), changes.pop("width", width), shapes,
                     **changes)
    return root


@pytest.mark.parametrize("case, expected", [
    ("outside", "outside the 96x72 image"),
    ("missing image", "which is missing"),
    ("size", "the labels were made on another image"),
    ("ambiguous", "not clear whether they are one object or several"),
    ("line", "covers no area"),
    ("unlabelled frame", "has no labelme file"),
    ("mixed layout", "labelme files and sub-folders"),
    ("foreign out", "not an earlier labelme import"),
])
def test_import_refuses_with_one_clear_sentence(case, expected, tabletop_dir, tmp_path, capsys):
    shapes = [("mug", None, "polygon", MUG)]
    root = _one_frame(tmp_path, tabletop_dir, {
        "outside": [("mug", None, "polygon", [(200, 100), (220, 100), (220, 120)])],
        "ambiguous": [("item", None, "polygon", MUG), ("item", None, "polygon", TWO_PARTS[0])],
        "line": [("edge", None, "line", [(1, 1), (20, 20)])],
    }.get(case, shapes), **({"width": 128} if case == "size" else {}))
    out = tmp_path / "dataset"
    if case == "missing image":
        (root / "00.png").unlink()
    if case == "unlabelled frame":
        shutil.copy(root / "00.png", root / "01.png")
    if case == "mixed layout":
        frames_of(tabletop_dir, root / "sequence", 1)
        write_as_labelme(root / "sequence" / "00.json", "00.png", 72, 96, shapes)
    if case == "foreign out":
        out.mkdir()
        (out / "notes.txt").write_text("mine")
    assert main(["data", "import", "labelme", str(root), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("stow: error: ") and expected in err and len(err.strip().splitlines()) == 1
    assert case == "foreign out" or not out.exists()


def test_import_accepts_what_is_not_ambiguous(tabletop_dir, tmp_path):
    """One identity twice in a frame is fine with a group id (parts of one object) or as the same
    drawing twice; an embedded image (imageData) stands in for a missing file, as in labelme."""
    root = _one_frame(tmp_path, tabletop_dir, [("item", None, "polygon", MUG), ("item", None, "polygon", MUG),
                                               ("item", 4, "polygon", TWO_PARTS[0]),
                                               ("item", 4, "polygon", TWO_PARTS[1])])
    payload = json.loads((root / "00.json").read_text())
    payload["imageData"] = base64.b64encode((root / "00.png").read_bytes()).decode("ascii")
    (root / "00.json").write_text(json.dumps(payload, indent=2))
    image = (root / "00.png").read_bytes()
    (root / "00.png").unlink()
    assert main(["data", "import", "labelme", str(root), "--out", str(tmp_path / "dataset")]) == 0
    data = ytvis.load(tmp_path / "dataset/annotations.json")
    assert len(data["annotations"]) == 2
    assert (tmp_path / "dataset" / data["videos"][0]["file_names"][0]).read_bytes() == image


def test_tracked_masks_come_back_through_labelme(tabletop_dir, tmp_path):
    """Pre-labelling: the labelme files of `stow track --labelme`, imported, give back every tracked mask."""
    weights = tiny_weights(tmp_path / "w.safetensors")
    height, width = frames_of(tabletop_dir, tmp_path / "frames", 6)
    out = tmp_path / "tracked"
    assert main(["track", "--weights", str(weights), "--input", str(tmp_path / "frames"), "--out", str(out),
                 "--labelme", "--delta-score", "0", "--quiet"]) == 0
    written = json.loads((out / "labelme/000.json").read_text(encoding="utf-8"))
    assert list(written) == ["version", "flags", "shapes", "imagePath", "imageData", "imageHeight", "imageWidth"]
    assert list(written["shapes"][0]) == ["label", "points", "group_id", "description", "shape_type", "flags", "mask"]
    assert written["imageData"] is None and (written["imageHeight"], written["imageWidth"]) == (height, width)
    assert (out / "labelme" / written["imagePath"]).read_bytes() == (tmp_path / "frames/00.png").read_bytes()

    assert main(["data", "import", "labelme", str(out / "labelme"), "--out", str(tmp_path / "dataset")]) == 0
    imported = {a["identity"]["group_id"]: a for a in ytvis.load(tmp_path / "dataset/annotations.json")["annotations"]}
    compared = 0
    for t in range(6):
        ids = cv2.imread(str(out / f"masks/{t:03d}.png"), cv2.IMREAD_UNCHANGED)
        for track_id in set(np.unique(ids)) - {0}:
            assert np.array_equal(ytvis.decode_mask(imported[track_id]["segmentations"][t]), ids == track_id)
            compared += 1
        assert all(a["segmentations"][t] is None for i, a in imported.items() if i not in set(np.unique(ids)))
    assert compared >= 6


def crafted_masks(height=40, width=50) -> dict[str, np.ndarray]:
    """Masks whose polygons are hard to get right: holes (entered by slits), a pinch, thin parts."""
    def canvas():
        return np.zeros((height, width), np.uint8)
    masks = {}
    m = canvas()
    m[5:30, 5:40] = 1
    m[12:22, 15:30] = 0
    masks["ring"] = m
    m = canvas()
    m[5:35, 5:45] = 1
    for y, x in ((10, 10), (10, 30), (25, 12), (24, 33)):
        m[y : y + 4, x : x + 5] = 0
    masks["four holes"] = m
    m = canvas()
    cv2.ellipse(m, (25, 20), (14, 8), 0, 0, 360, 1, -1)
    m[20, 14:20] = 0  # a hole level with the outline's leftmost points: its slit is horizontal
    masks["horizontal slit"] = m
    m = canvas()
    cv2.ellipse(m, (20, 15), (8, 9), 0, 0, 360, 1, -1)
    m[14, 17:19] = 0  # a small hole whose slit, drawn as a polygon, loses a pixel beside the outline
    masks["small hole"] = m
    m = canvas()
    m[5:15, 5:15] = 1
    m[15:25, 15:25] = 1  # touching at a corner: one part, its outline passing the pinch twice
    masks["pinch"] = m
    m = canvas()
    m[10, 5:40] = 1
    m[12:38, 3] = 1
    masks["one-pixel lines"] = m
    m = canvas()
    m[20, 20] = 1
    masks["single pixel"] = m
    m = canvas()
    cv2.circle(m, (25, 20), 15, 1, -1)
    cv2.circle(m, (25, 20), 13, 0, -1)
    cv2.circle(m, (25, 20), 6, 1, -1)  # an island in the hole: a second part of the same object
    masks["ring round an island"] = m
    return {name: m.astype(bool) for name, m in masks.items()}


def test_masks_come_back_exactly_through_labelme_files(tmp_path):
    """Each crafted mask, written as stow track writes labelme files and read back by the import, gives
    back every pixel, no more and no fewer."""
    masks = crafted_masks()
    folder = tmp_path / "labelme"
    folder.mkdir()
    for t, mask in enumerate(masks.values()):
        cv2.imwrite(str(folder / f"{t:03d}.png"), np.zeros((*mask.shape, 3), np.uint8))
        shapes = frame_shapes({t + 1: mask}, {t + 1: 1.0})
        write_label_file(folder / f"{t:03d}.json", label_file_json(shapes, f"{t:03d}.png", *mask.shape))
    assert main(["data", "import", "labelme", str(folder), "--out", str(tmp_path / "dataset")]) == 0
    imported = {a["identity"]["group_id"]: a for a in ytvis.load(tmp_path / "dataset/annotations.json")["annotations"]}
    for t, (name, mask) in enumerate(masks.items()):
        back = ytvis.decode_mask(imported[t + 1]["segmentations"][t])
        assert np.array_equal(back, mask), f"{name}: {(mask & ~back).sum()} pixels lost, {(back & ~mask).sum()} added"


def test_tracking_a_dataset_writes_a_labelme_folder_per_video(tabletop_dir, tmp_path):
    weights = tiny_weights(tmp_path / "w.safetensors")
    out = tmp_path / "tracked"
    assert main(["track", "--weights", str(weights), "--data", str(tabletop_dir), "--out", str(out), "--labelme",
                 "--delta-score", "0", "--quiet"]) == 0
    assert main(["data", "import", "labelme", str(out / "labelme"), "--out", str(tmp_path / "dataset")]) == 0
    results = ytvis.load(out / "results.json")
    summary = check_dataset(tmp_path / "dataset", progress=False)
    assert (summary.videos, summary.frames) == (2, 12)
    assert summary.objects == sum(any(r["segmentations"]) for r in results)


def test_a_rerun_keeps_corrections_made_in_labelme(tabletop_dir, tmp_path, capsys):
    """The README has people correct tracked/labelme in place: a rerun into the same --out replaces an
    untouched labelme/ but refuses, before any work, to delete one that was changed since."""
    weights = tiny_weights(tmp_path / "w.safetensors")
    frames_of(tabletop_dir, tmp_path / "frames", 3)
    out = tmp_path / "tracked"
    track = ["track", "--weights", str(weights), "--input", str(tmp_path / "frames"), "--out", str(out), "--labelme",
             "--delta-score", "0", "--quiet"]
    assert main(track) == 0
    assert main(track) == 0  # nothing changed: replaced
    corrected = out / "labelme/001.json"
    payload = json.loads(corrected.read_text(encoding="utf-8"))
    payload["shapes"] = payload["shapes"][1:]  # a false alarm deleted in labelme
    corrected.write_text(json.dumps(payload, indent=2), encoding="utf-8")
    capsys.readouterr()
    for again in (track, [a for a in track if a != "--labelme"]):  # without, a rerun would drop labelme/ too
        assert main(again) == 1
        err = capsys.readouterr().err
        assert "001.json has changed" in err and "copy the corrections elsewhere" in err and "another --out" in err
        assert len(err.strip().splitlines()) == 1
        assert json.loads(corrected.read_text(encoding="utf-8")) == payload
    (out / "labelme/SHA256SUMS").unlink()  # no record of what stow wrote: nothing there can be known to be its own
    assert main(track) == 1


def test_a_dataset_s_labelme_folder_is_replaced_whole_under_safe_names(tabletop_dir, tmp_path):
    """Video names become folder names inside labelme/ (no '/' or '..' leading out, no two videos in one
    folder), and a rerun leaves no labelme files of videos that are gone."""
    data = tmp_path / "data"
    shutil.copytree(tabletop_dir, data)
    annotations = ytvis.load(data / "annotations.json")
    for video in annotations["videos"]:
        video["name"] = "../escape"
    (data / "annotations.json").write_text(json.dumps(annotations))
    weights = tiny_weights(tmp_path / "w.safetensors")
    out = tmp_path / "deep/tracked"
    track = ["track", "--weights", str(weights), "--data", str(data), "--out", str(out), "--labelme",
             "--delta-score", "0", "--quiet"]
    assert main(track) == 0
    assert sorted(p.name for p in (out / "labelme").iterdir() if p.is_dir()) == ["_escape", "_escape-2"]
    assert not (tmp_path / "deep/escape").exists() and not (tmp_path / "escape").exists()
    assert len(list((out / "labelme/_escape-2").glob("*.json"))) == annotations["videos"][1]["length"]

    annotations["videos"] = annotations["videos"][:1]
    annotations["annotations"] = [a for a in annotations["annotations"] if a["video_id"] == 1]
    (data / "annotations.json").write_text(json.dumps(annotations))
    assert main(track) == 0
    assert sorted(p.name for p in (out / "labelme").iterdir() if p.is_dir()) == ["_escape"]


def test_import_orders_frames_by_number_and_names_the_folder_given_as_dot(tabletop_dir, tmp_path, monkeypatch):
    root = tmp_path / "shots"
    height, width = frames_of(tabletop_dir, root, 3)
    for old, new in (("00", "img1"), ("01", "img2"), ("02", "img10")):
        (root / f"{old}.png").rename(root / f"{new}.png")
        write_as_labelme(root / f"{new}.json", f"{new}.png", height, width, [("mug", None, "polygon", MUG)])
    monkeypatch.chdir(root)
    assert main(["data", "import", "labelme", ".", "--out", str(tmp_path / "dataset")]) == 0
    video = ytvis.load(tmp_path / "dataset/annotations.json")["videos"][0]
    assert video["name"] == "shots"
    assert video["file_names"] == [f"videos/shots/rgb/{n}.png" for n in ("img1", "img2", "img10")]


def test_frame_names_sort_as_the_frames_at_any_length():
    assert frame_stems(3) == ["000", "001", "002"]
    stems = frame_stems(1001)
    assert sorted(stems) == stems and stems[-1] == "1000"


def _peak_import_memory(tmp_path, frames: int) -> int:
    """Peak bytes traced while importing `frames` 640x480 frames of five objects each."""
    root = tmp_path / f"shots-{frames}"
    root.mkdir()
    cv2.imwrite(str(root / "blank.png"), np.zeros((480, 640, 3), np.uint8))
    objects = [(f"box-{k}", None, "rectangle", [(20 + 120 * k, 20), (110 + 120 * k, 400)]) for k in range(5)]
    for t in range(frames):
        shutil.copy(root / "blank.png", root / f"{t:02d}.png")
        write_as_labelme(root / f"{t:02d}.json", f"{t:02d}.png", 480, 640, objects)
    (root / "blank.png").unlink()
    tracemalloc.start()
    try:
        import_labelme(root, tmp_path / f"dataset-{frames}")
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_import_memory_does_not_grow_with_the_frames(tmp_path):
    """Each frame's masks are RLE-encoded as it is read, so a sequence four times as long needs about the
    same memory, not four times the frames' masks."""
    assert _peak_import_memory(tmp_path, 16) < 1.5 * _peak_import_memory(tmp_path, 4)


def test_import_reads_mask_and_oriented_rectangle_shapes_as_labelme_writes_them(tabletop_dir, tmp_path):
    """A mask shape (labelme's AI masks: a base64 PNG patch, its box corners as points, placed at the
    first corner truncated to whole pixels, as labelme does) and an oriented rectangle (four corners)."""
    patch = np.zeros((6, 9), np.uint8)
    patch[1:5, 2:8] = 255
    patch[2, 4] = 0
    encoded = base64.b64encode(cv2.imencode(".png", patch)[1].tobytes()).decode("ascii")
    root = _one_frame(tmp_path, tabletop_dir, [("diamond", None, "oriented_rectangle", [(40, 10), (50, 20), (40, 30),
                                                                                        (30, 20)])])
    payload = json.loads((root / "00.json").read_text())
    payload["shapes"].append({"label": "cup", "points": [[10.7, 5.6], [18.7, 10.6]], "group_id": None,
                              "description": "", "shape_type": "mask", "flags": {}, "mask": encoded})
    (root / "00.json").write_text(json.dumps(payload, indent=2))
    assert main(["data", "import", "labelme", str(root), "--out", str(tmp_path / "dataset")]) == 0
    data = ytvis.load(tmp_path / "dataset/annotations.json")
    masks = {a["identity"]["label"]: ytvis.decode_mask(a["segmentations"][0]) for a in data["annotations"]}
    cup = np.zeros_like(masks["cup"])
    cup[5:11, 10:19] = patch > 0  # at x 10, y 5: truncated, not rounded
    assert np.array_equal(masks["cup"], cup)
    ys, xs = np.mgrid[: cup.shape[0], : cup.shape[1]]
    assert np.array_equal(masks["diamond"], abs(xs - 40) + abs(ys - 20) <= 10)  # corners on pixel centres, edges in


def test_a_hole_s_slit_is_found_in_memory_linear_in_the_points():
    """The nearest outline point of a hole comes from a k-d tree, not from every pair of points (which
    for ragged outlines of thousands of points each took hundreds of MB)."""
    angles = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    outline = np.stack([500 + 400 * np.cos(angles), 500 + 400 * np.sin(angles)], 1).round().astype(np.int32)
    hole = np.stack([500 + 200 * np.cos(-angles), 480 + 200 * np.sin(-angles)], 1).round().astype(np.int32)
    tracemalloc.start()
    try:
        points = with_holes(outline, [hole])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(points) == len(outline) + len(hole) + 2  # the hole walked round, and both slit ends repeated
    assert peak < 50 * points.nbytes  # all pairs (4000 x 4000 x 2 float64 distances) took thousands of times that
