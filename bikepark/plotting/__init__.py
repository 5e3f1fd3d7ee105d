"""Figures (matplotlib, never pyplot): the paper's figures and the run report's pages
(:mod:`.figures`) and the pole map of the analysis (:mod:`.poles`). Plot functions take
data and an optional ``ax`` and return the figure; only the report decides PDF or PNG."""
