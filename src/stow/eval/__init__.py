"""Evaluation of YouTube-VIS results: video AP (the paper's metric), image AP and tracking metrics;
stow.eval.evaluate scores a results file with all of them."""
