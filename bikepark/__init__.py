"""bikepark: batch experiments and reports for the polar-coordinate parking law of the
kinematic bicycle (Todorovski, Kim, Astolfi, Krstic).

Layers import one way: the numerical core (:mod:`bikepark.law`, :mod:`bikepark.model`,
:mod:`bikepark.simulate`, :mod:`bikepark.engines`, :mod:`bikepark.metrics`) knows nothing
of YAML, Parquet, matplotlib or click; specs and storage sit above it; figures and
reports above that; the CLI (:mod:`bikepark.cli`) on top. Importing this package
imports nothing heavy.
"""

__version__ = "0.1.0"
