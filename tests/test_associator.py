"""The associator on hand-made tokens: identities survive reordering, new objects open trajectories,
the false-alarm threshold decides between the two, "max", "latest" and "mean" differ as documented,
the overlap term keeps the ids of objects that stay put and the colour term those that look alike to the embedding."""

from __future__ import annotations

import numpy as np
import pytest

from stow.track.associator import Associator, Token


def unit(*v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


A, B, C = unit(1, 0, 0), unit(0, 1, 0), unit(0, 0, 1)


def frame(t, *embeddings, score=0.9):
    return [Token(frame=t, score=score, embedding=e) for e in embeddings]


def test_identity_kept_through_reordering():
    assoc = Associator()
    first = assoc.step(frame(0, A, B, C))
    assert first == [1, 2, 3]
    # the same objects, shuffled and slightly changed in appearance
    second = assoc.step(frame(1, unit(0.1, 0, 1), unit(1, 0.2, 0), unit(0, 1, -0.1)))
    assert second == [3, 1, 2]


def test_new_object_opens_a_trajectory_and_low_scores_are_dropped():
    assoc = Associator()
    assoc.step(frame(0, A))
    tokens = frame(1, B, A) + [Token(frame=1, score=0.5, embedding=C)]
    assert assoc.step(tokens) == [2, 1, -1]
    assert [len(t.members) for t in assoc.trajectories] == [2, 1]


@pytest.mark.parametrize("delta_match, expected", [(0.2, 1), (0.9, 2)])
def test_false_alarm_threshold(delta_match, expected):
    """A token with cosine 0.6 to the only trajectory joins it when delta_match < 0.6, else starts anew."""
    assoc = Associator(delta_match=delta_match)
    assoc.step(frame(0, A))
    assert assoc.step(frame(1, unit(0.6, 0.8, 0))) == [expected]


def test_similarity_is_max_over_members_unlike_latest():
    """Object seen as A, then as B (appearance changed); a third view close to A matches under the
    paper's max rule but not under the public code's latest-member rule."""
    drifted = unit(0.5, 1, 0)  # cos(A) = 0.45 > delta_match: joins trajectory 1
    for rule, expected in (("max", [1]), ("latest", [2])):
        assoc = Associator(similarity=rule, delta_match=0.3)
        assoc.step(frame(0, A))
        assert assoc.step(frame(1, drifted)) == [1]
        assoc.trajectories[0].members[-1].embedding = B  # the latest member now looks like B
        assert assoc.step(frame(2, unit(1, 0, 0.05))) == expected


def test_two_tokens_never_join_one_trajectory_in_a_frame():
    assoc = Associator()
    assoc.step(frame(0, A))
    assert sorted(assoc.step(frame(1, A, unit(1, 0.05, 0)))) == [1, 2]


def test_mean_rule_outvotes_one_odd_view():
    """Seen as A twice and once as B, the object's mean points at A: a view like B joins it under the max
    rule (cosine 1 with that member) but not under the mean (cosine 1/sqrt(5) = 0.45 < delta_match 0.5)."""
    for rule, expected in (("max", [1]), ("mean", [2])):
        assoc = Associator(similarity=rule, delta_match=0.5)
        for t in range(3):
            assoc.step(frame(t, A))
        assoc.trajectories[0].members[-1].embedding = B
        assert assoc.step(frame(3, B)) == expected


def at(embedding, footprint, t):
    return Token(frame=t, score=0.9, embedding=embedding, footprint=footprint)


def test_overlap_keeps_the_ids_of_objects_that_stay_put():
    """Two look-alike objects whose appearance drifts towards each other's: appearance alone swaps their
    ids, the overlap of their footprints with where each was keeps them."""
    left, right = np.zeros((4, 8), bool), np.zeros((4, 8), bool)
    left[:, :4], right[:, 4:] = True, True
    drifted = unit(0.8, 0.6, 0), unit(0.6, 0.8, 0)  # the left object now looks more like the right's first view
    for weight, expected in ((0.0, [2, 1]), (0.5, [1, 2])):
        assoc = Associator(overlap_weight=weight)
        assoc.step([at(A, left, 0), at(B, right, 0)])
        assert assoc.step([at(drifted[1], left, 1), at(drifted[0], right, 1)]) == expected


def test_overlap_needs_footprints_from_the_first_frame():
    assoc = Associator(overlap_weight=0.5)
    with pytest.raises(ValueError, match="footprint"):
        assoc.step(frame(0, A))  # a trajectory without one could never be compared later
    assert Associator(overlap_weight=0.5).step([Token(frame=0, score=0.1, embedding=A)]) == [-1]  # dropped tokens: fine


def test_colour_tells_apart_objects_the_embedding_confuses():
    """Two objects whose embeddings drift towards each other's but whose colours stay: the embedding
    alone swaps their ids, with the colour term each keeps its own (one member each, so every rule
    reads the same colour)."""
    red, blue = unit(1, 0, 0), unit(0, 0, 1)
    drifted = unit(0.8, 0.6, 0), unit(0.6, 0.8, 0)
    for rule in ("max", "latest", "mean"):
        for weight, expected in ((0.0, [2, 1]), (0.5, [1, 2])):
            assoc = Associator(similarity=rule, colour_weight=weight)
            assoc.step([Token(0, 0.9, A, colour=red), Token(0, 0.9, B, colour=blue)])
            second = [Token(1, 0.9, drifted[1], colour=red), Token(1, 0.9, drifted[0], colour=blue)]
            assert assoc.step(second) == expected


def test_colour_needs_every_token_s_histogram():
    with pytest.raises(ValueError, match="colour"):
        Associator(colour_weight=0.5).step(frame(0, A))


def test_bad_rule_and_thresholds_are_refused():
    with pytest.raises(ValueError, match="similarity"):
        Associator(similarity="median")
    with pytest.raises(ValueError, match="overlap_weight"):
        Associator(overlap_weight=-0.1)
    with pytest.raises(ValueError, match="colour_weight"):
        Associator(colour_weight=-0.1)
    with pytest.raises(ValueError, match="delta_match must be a finite number"):
        Associator(delta_match=float("nan"))
