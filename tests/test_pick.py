"""stow pick: real MuJoCo trials, the real suction cup, grasp points on hand-made masks and depth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.ndimage import distance_transform_edt

from stow import pretrained
from stow.cli import main
from stow.benchmark.report import kept_sections
from stow.robot.grasp import FOOTPRINT, grasp_point
from stow.robot.levels import LEVELS
from stow.robot.outcome import format_rate, score_pick
from stow.robot.perception import Oracle, newborn_track, resolve_methods
from stow.robot.run import pick_all
from stow.robot.suction import LIFTED, LIP_TRAVEL
from stow.robot.trial import make_trial
from stow.track.tracks import Track

SMALL = (160, 120)
FOCAL = 200.0
INTRINSICS = np.array([[FOCAL, 0, 79.5], [0, FOCAL, 59.5], [0, 0, 1.0]])


@pytest.fixture(scope="module")
def shelf_trial():
    trial = make_trial("shelf", LEVELS["few"], seed=0, index=1, width=SMALL[0], height=SMALL[1])
    yield trial
    trial.close()


def test_an_oracle_trial_lifts_the_requested_object_and_only_it(shelf_trial):
    trial = shelf_trial
    assert len(trial.placements) == 3 and [t for t, _ in trial.placements] == [0, 1, 2]  # one stow per snapshot
    assert trial.target_visible
    before = {i: trial.physics.pose(i)[0] for i in np.flatnonzero(trial.physics.active)}
    attempts = pick_all(trial, Oracle())
    assert [a["outcome"] for a in attempts] == ["success", "success"]
    assert all(a["lifted"] == [trial.target] for a in attempts)
    # pick_all leaves the scene as it found it: every method and rule picks from the same state
    assert all(np.allclose(trial.physics.pose(i)[0], pos) for i, pos in before.items())
    # the cup really carries it: run the last pick again and look at the object
    state, start = trial.save_state(), trial.physics.pose(trial.target)[0]
    grasp = grasp_point(trial.truth == trial.target, trial.depths[-1], trial.intrinsics)
    rotation, origin = trial.cam_to_world[:3, :3], trial.cam_to_world[:3, 3]
    result = trial.cup.pick(rotation @ grasp.point + origin, rotation @ grasp.normal, trial.lift)
    assert result.sealed_points >= 7 and result.sealed_object == trial.target
    assert np.dot(trial.physics.pose(trial.target)[0] - start, trial.lift) >= LIFTED
    trial.restore_state(state)


def test_the_same_seed_gives_the_same_trial_and_the_same_picks(shelf_trial):
    again = make_trial("shelf", LEVELS["few"], seed=0, index=1, width=SMALL[0], height=SMALL[1])
    try:
        assert again.placements == shelf_trial.placements and again.k == shelf_trial.k
        assert all(np.array_equal(a, b) for a, b in zip(again.images, shelf_trial.images))
        assert all(np.array_equal(a, b) for a, b in zip(again.depths, shelf_trial.depths))
        assert pick_all(again, Oracle()) == pick_all(shelf_trial, Oracle())
    finally:
        again.close()
    other = make_trial("shelf", LEVELS["few"], seed=0, index=2, width=SMALL[0], height=SMALL[1])
    try:
        assert not np.array_equal(other.images[0], shelf_trial.images[0])
    finally:
        other.close()


def test_an_object_removed_from_the_bin_is_reported_absent_not_picked():
    # trial 38 of seed 0: the object placed 3rd is picked out of the bin by the protocol before the last snapshot
    trial = make_trial("shelf", LEVELS["rearranged"], seed=0, index=38, width=96, height=72)
    try:
        assert not trial.physics.active[trial.target] and not trial.target_visible
        assert Oracle().name_target(trial) is None
        attempts = pick_all(trial, Oracle())
        assert all(a["outcome"] == "success" and a["detail"] == "absent, said so" and a["lifted"] is None
                   for a in attempts)
        # a method that names any mask for the removed object picked something else: a tracking failure
        other = next(i for i in np.unique(trial.truth) if i >= 0)
        assert score_pick(trial, trial.truth == other, None).outcome == "wrong object"
    finally:
        trial.close()


def test_a_tracker_names_the_track_born_at_the_placement_and_its_last_mask():
    seen = np.ones((4, 4), bool)
    earlier = Track(1, 0.9, [seen, seen, seen])
    gone = Track(2, 0.8, [None, seen, None])  # born at the 2nd snapshot, not in the last
    stays = Track(3, 0.7, [None, None, seen])
    weak = Track(4, 0.6, [None, seen, seen])
    assert newborn_track([earlier, gone, stays, weak], 1) is gone  # the better score of the two born there
    assert newborn_track([earlier, gone, stays, weak], 1).masks[-1] is None  # so: not in view
    assert newborn_track([earlier, gone, stays], 0) is earlier
    assert newborn_track([earlier, stays], 1) is None  # nothing new there: nothing found


def _mask():
    return np.zeros((120, 160), bool)


def _rays() -> np.ndarray:
    u, v = np.meshgrid(np.arange(160), np.arange(120))
    return np.stack([(u - INTRINSICS[0, 2]) / FOCAL, (v - INTRINSICS[1, 2]) / FOCAL, np.ones(u.shape)], axis=-1)


def plane_depth(normal, through=(0.0, 0.0, 0.8)) -> np.ndarray:
    """The depth image of the plane with this normal through this camera-frame point."""
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    return (np.dot(normal, through) / (_rays() @ normal)).astype(np.float32)


def test_both_rules_aim_at_a_flat_square_on_a_plane_and_point_the_cup_at_the_camera():
    depth = plane_depth([0, 0, -1])
    mask = _mask()
    mask[30:90, 50:110] = True
    for rule in ("centre", "flat-interior"):
        grasp = grasp_point(mask, depth, INTRINSICS, rule)
        assert abs(grasp.pixel[0] - 79.5) <= 1 and abs(grasp.pixel[1] - 59.5) <= 1
        assert np.allclose(grasp.normal, [0, 0, -1], atol=1e-6) and grasp.rim_gap < 1e-6
        assert grasp.point[2] == pytest.approx(0.8)


def test_the_flat_interior_avoids_a_crease_that_the_mask_centre_lands_on():
    # a roof: two faces at 45 degrees meeting along the middle column, like a box seen over its edge
    left, right = [-1, 0, -1], [1, 0, -1]
    depth = np.where(_rays()[..., 0] < 0, plane_depth(left), plane_depth(right))
    mask = _mask()
    mask[20:100, 40:120] = True  # centred on the crease
    centre = grasp_point(mask, depth, INTRINSICS, "centre")
    ours = grasp_point(mask, depth, INTRINSICS, "flat-interior")
    assert abs(centre.pixel[0] - 79.5) <= 1 and centre.rim_gap > LIP_TRAVEL  # the lip would not close
    radius = FOCAL * FOOTPRINT / depth[mask].min()
    assert abs(ours.pixel[0] - 79.5) > radius and ours.rim_gap < 1e-6  # wholly on one face
    face = left if ours.pixel[0] < 79.5 else right
    assert np.allclose(ours.normal, np.array(face) / np.sqrt(2), atol=1e-6)  # and it is that face's normal


def test_the_flat_interior_sits_where_an_l_shaped_mask_is_widest_off_its_centroid():
    depth = plane_depth([0, 0, -1], (0, 0, 1.0))
    mask = _mask()
    mask[10:110, 10:40] = True  # a thick upright
    mask[90:110, 10:150] = True  # and a long thin foot
    centre = grasp_point(mask, depth, INTRINSICS, "centre")
    ours = grasp_point(mask, depth, INTRINSICS, "flat-interior")
    ys, xs = np.nonzero(mask)
    assert not mask[int(round(ys.mean())), int(round(xs.mean()))]  # the centroid lies off the mask,
    assert mask[centre.pixel[1], centre.pixel[0]]  # so the rule takes the nearest pixel that has a plane
    assert np.hypot(centre.pixel[0] - xs.mean(), centre.pixel[1] - ys.mean()) < 25
    inside = distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]  # distance to the nearest pixel off the mask
    assert inside[ours.pixel[1], ours.pixel[0]] >= inside.max() - 1  # the widest place: by the inner corner


def test_depth_holes_at_the_point_are_bridged_by_the_plane_and_too_few_readings_give_none():
    normal = np.array([0, -0.5, -1]) / np.sqrt(1.25)  # facing the camera and the image's top
    depth = plane_depth(normal)
    mask = _mask()
    mask[30:90, 50:110] = True
    depth[57:64, 77:84] = 0  # no readings at the centre, in a hole narrower than the cup's footprint
    grasp = grasp_point(mask, depth, INTRINSICS, "centre")
    assert grasp.pixel == (80, 60)
    assert grasp.point[2] == pytest.approx(float(plane_depth(normal)[60, 80]), abs=1e-6)
    assert np.allclose(grasp.normal, normal, atol=1e-6)
    sparse = np.zeros_like(depth)
    sparse[40, 60:63] = 0.7
    assert grasp_point(mask, sparse, INTRINSICS, "flat-interior") is None


def test_methods_without_weights_say_what_to_pass(capsys, tmp_path, monkeypatch):
    with pytest.raises(ValueError, match=r"--weights minvis=FILE .*'per-frame'"):
        resolve_methods("oracle,minvis", "tabletop")
    monkeypatch.setattr(pretrained, "FOLDER", tmp_path)  # an installation that ships no weights
    with pytest.raises(ValueError, match=r"no shipped shelf weights .*--weights stow=FILE"):
        resolve_methods("stow", "shelf")
    assert main(["pick", "--scene", "shelf", "--method", "stow-no-mfa", "--trials", "1"]) == 1
    assert "--weights stow-single-frame=FILE" in capsys.readouterr().err


def test_stow_pick_prints_rates_writes_its_files_and_a_report_section_the_benchmark_keeps(tmp_path, capsys):
    out, report = tmp_path / "picking", tmp_path / "results.md"
    report.write_text("# Results\n\nbenchmark tables\n")
    args = ["pick", "--scene", "shelf", "--method", "oracle", "--trials", "1", "--level", "few", "--seed", "0",
            "--size", "96x72", "--out", str(out), "--report", str(report), "--quiet"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "shelf.json").read_text())
    result = summary["methods"]["oracle"]["results"]["flat-interior"]["few"]
    assert format_rate(result["successes"], 1) in printed and result["trials"] == 1
    assert (out / "shelf.png").stat().st_size > 0 and len(summary["records"]) == 2
    assert summary["command"] == "stow " + " ".join(a for a in args if a != "--quiet")
    assert main(args) == 0  # a rerun replaces the section
    text = report.read_text()
    assert text.startswith("# Results\n\nbenchmark tables\n") and text.count("## Simulated pick-by-order") == 1
    assert "| oracle | flat interior (ours) | few |" in text
    assert kept_sections(report) == ([], [text[text.index("<!-- begin stow-pick -->"):].rstrip("\n") + "\n"])
