"""The methods of the comparison: how each is trained (config overrides on the scene's config, so
every method shares the data, backbone, image count and schedule) and how it tracks, beside the
paper's own figures for it. Methods that differ only in how they track share one training run.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from stow.names import chosen

# no multi-frame attention and no tracking terms: MinVIS's image model; in VITA, its frame decoder's objective
FRAME_LOSSES_ONLY = ("model.multi_frame=false", "loss.contrastive_weight=0", "loss.softmax_weight=0")


@dataclass(frozen=True)
class Method:
    name: str
    title: str
    run: str  # the training run whose weights it uses
    overrides: tuple[str, ...]  # on top of the scene's config
    tracker: str  # "stow", "minvis", "sift" or "video_queries"
    options: dict = field(default_factory=dict)  # for the tracker
    paper: dict = field(default_factory=dict)  # the paper's figures, see PAPER_SOURCES


METHODS = {m.name: m for m in (
    Method("stow", "STOW", "stow", (), "stow",
           paper={"shelf_real": (55.6, 81.3), "tabletop_real": (49.7, 75.4), "tabletop_syn": (74.1, 89.3),
                  "tabletop_syn_image": (87.6, 95.3)}),
    Method("stow-single-frame", "STOW without multi-frame attention", "stow-single-frame",
           ("model.multi_frame=false",), "stow",
           paper={"shelf_real": (51.8, 78.7), "tabletop_real": (44.4, 68.5)}),
    Method("stow-latest-member", "STOW, latest-member similarity (public code's rule)", "stow", (), "stow",
           options={"similarity": "latest"}),
    Method("minvis", "MinVIS", "per-frame", FRAME_LOSSES_ONLY, "minvis",
           paper={"shelf_real": (6.3, 21.2), "tabletop_real": (0.7, 0.0), "tabletop_syn": (0.3, 2.6),
                  "tabletop_syn_image": (82.4, 91.8)}),
    Method("mask2former-video", "Mask2Former-video", "mask2former-video",
           ("model.architecture=mask2former_video",) + FRAME_LOSSES_ONLY, "video_queries",
           paper={"shelf_real": (35.0, 66.1), "tabletop_real": (27.7, 56.7), "tabletop_syn": (71.6, 83.7),
                  "tabletop_syn_image": (72.8, 82.6)}),
    Method("vita", "VITA", "vita", ("model.architecture=vita",) + FRAME_LOSSES_ONLY, "video_queries",
           paper={"shelf_real": (42.7, 70.1), "tabletop_real": (26.6, 55.0), "tabletop_syn": (69.4, 81.9),
                  "tabletop_syn_image": (70.6, 80.2)}),
    Method("sift", "Segment-then-track (SIFT)", "per-frame", FRAME_LOSSES_ONLY, "sift",
           paper={"tabletop_syn_image": (67.3, 82.9)}),  # the paper's UCN, image AP only
)}

PAPER_SOURCES = {
    "shelf_real": "Table 1: shelf, trained on synthetic data, tested on real data, ResNet-50",
    "tabletop_real": "Table 1: tabletop, trained on synthetic data, tested on real data, ResNet-50",
    "tabletop_syn": "appendix table: synthetic tabletop validation set (unseen objects), video AP",
    "tabletop_syn_image": "appendix table: synthetic tabletop validation set, image AP (UCN for segment-then-track)",
}


def parse_methods(text: str | None) -> list[Method]:
    """A comma-separated list of method names (None = all), in the order given."""
    if text is None:
        return list(METHODS.values())
    return chosen(text, METHODS, "method")
