"""The ``numba`` engine: one compiled adaptive integrator (:mod:`.integrator`) bound to the
paper's loop and to continuous control (:mod:`.models`), the exact sampled-data kernel
(:mod:`.sampled`, :mod:`.exact`), the kernel codes (:mod:`.codes`), the numerical core
compiled from its own source (:mod:`.compiler`, :mod:`.cache`), driven per chunk by
:mod:`.engine`. Importing this package imports numba; nothing compiles until a kernel is
first used."""
