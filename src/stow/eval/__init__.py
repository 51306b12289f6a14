"""Evaluation of YouTube-VIS results: video AP (the paper's metric), image AP and tracking metrics."""

from stow.eval.evaluate import evaluate, format_table

__all__ = ["evaluate", "format_table"]
