"""python-control analyses of the closed loop (:mod:`.linearization`): linearization at
the target, eigenvalues and rates, controllability of the plant, a cross-check of the
simulator. python-control (which imports matplotlib) is imported only inside the
functions that need it."""
