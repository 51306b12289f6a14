"""Simulated pick-by-order, the paper's robot experiment in MuJoCo: objects are stowed one at a time
and photographed after each placement (trial.py, levels.py), a method names the mask of the object
placed k-th in the last frame (perception.py), a grasp point is chosen on it from the depth image
(grasp.py) and a suction cup picks there (suction.py); outcome.py scores a trial, run.py runs
`stow pick`, strip.py draws one trial per method.
"""
