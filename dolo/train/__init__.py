"""DOLO training pieces: the ordinal heads' maths, the loss and label-keeping augmentation (torch for training only)."""
