"""bikepark: batch experiments and reports for the polar-coordinate parking law of the
kinematic bicycle (Todorovski, Kim, Astolfi, Krstic).

The package is layered; each layer imports only the layers below it (a test walks the
import graph and fails on an upward import or a cycle), and ``docs/architecture.md``
tours them. Importing this package imports nothing heavy.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    #: The version of the installed distribution: pyproject.toml holds the one number.
    __version__ = _version("bikepark")
except PackageNotFoundError:  # pragma: no cover (a checkout on sys.path, not installed)
    raise ImportError("bikepark is not installed, so it has no version: pip install -e . "
                      "(or make .venv/.installed) in the checkout") from None

#: The layers, bottom first: subpackages or modules of ``bikepark`` per layer.
LAYERS = (
    ("errors", "params", "progress", "interrupts"),  # exceptions, parameter records, the
                                        # progress protocol, the signals that stop work
    ("plant",),                         # the bicycle, its configuration, its actuators
    ("planning",),                      # open-loop plans (Reeds-Shepp, time-optimal) for trackers
    ("controllers",),                   # the controller interface and its implementations
    ("sim",),                           # cases, trajectories, metrics, engines
    ("analysis",),                      # python-control analyses
    ("iotools",),                       # the run-directory format
    ("experiment",),                    # specs, the runner, executors
    ("plotting",),                      # figures (matplotlib, no pyplot)
    ("report", "analyze", "animate"),   # what the commands produce
    ("cli", "__main__"),                # the command line
)
