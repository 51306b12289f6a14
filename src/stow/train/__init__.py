"""Training: Hungarian matching, point-sampled mask losses and STOW's criterion (`stow.train.losses`)."""
