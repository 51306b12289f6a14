"""`stow benchmark`: the paper's comparison (its Tables 1-3 and the appendix table) on our data."""
