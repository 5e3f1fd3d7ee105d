"""Input and output: the run directory (:mod:`.rundir`), the one owner of its format.
Above the numerical core; below the experiment layer, the figures and the CLI."""
