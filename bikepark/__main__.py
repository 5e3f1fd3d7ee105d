"""``python -m bikepark``: the same CLI as the ``bikepark`` console script."""

from .cli import main

if __name__ == "__main__":  # guard: spawn/forkserver workers import this as __mp_main__
    main()
